// Load each file given on the command line with three.js GLTFLoader under
// Node and print one JSON line per file:
//   {"file", "error": null | message, "meshes", "primitives", "vertices",
//    "triangles", "skinned", "animations", "textured"}
// "meshes" counts THREE.Mesh objects in the loaded scene (three.js makes one
// per primitive per node, so "primitives" is the same number), "vertices"
// the sum of their position counts. Exits 1 if any file fails to load.
//
// Node lacks the browser globals GLTFLoader uses; these stand-ins are
// enough for geometry (textures are created, pixels are not decoded).
import { readFile } from 'node:fs/promises';

globalThis.self ??= globalThis;
globalThis.ProgressEvent ??= class ProgressEvent extends Event {
  constructor(type, init = {}) {
    super(type);
    this.lengthComputable = init.lengthComputable ?? false;
    this.loaded = init.loaded ?? 0;
    this.total = init.total ?? 0;
  }
};
globalThis.createImageBitmap ??= async () => ({ width: 1, height: 1, close() {} });

const { GLTFLoader } = await import('three/examples/jsm/loaders/GLTFLoader.js');

const files = process.argv.slice(2);
if (files.length === 0) {
  console.error('usage: node three_load.mjs FILE...');
  process.exit(2);
}

function parse(loader, data) {
  return new Promise((resolve, reject) => loader.parse(data, '', resolve, reject));
}

let failed = false;
for (const file of files) {
  const out = { file, error: null, meshes: 0, primitives: 0, vertices: 0, triangles: 0,
    skinned: 0, animations: 0, textured: 0 };
  try {
    const buf = await readFile(file);
    const data = buf.buffer.slice(buf.byteOffset, buf.byteOffset + buf.byteLength);
    const gltf = await parse(new GLTFLoader(), data);
    gltf.scene.updateMatrixWorld(true);
    gltf.scene.traverse((o) => {
      if (!o.isMesh) return;
      out.meshes += 1;
      out.primitives += 1;
      if (o.isSkinnedMesh) out.skinned += 1;
      const g = o.geometry;
      const n = g.attributes.position.count;
      out.vertices += n;
      out.triangles += g.index ? g.index.count / 3 : n / 3;
      const mats = Array.isArray(o.material) ? o.material : [o.material];
      if (mats.some((m) => m && m.map)) out.textured += 1;
      for (const v of g.attributes.position.array) {
        if (!Number.isFinite(v)) throw new Error('non-finite position');
      }
      if (g.attributes.normal) {
        for (const v of g.attributes.normal.array) {
          if (!Number.isFinite(v)) throw new Error('non-finite normal');
        }
      }
    });
    out.animations = gltf.animations.length;
  } catch (e) {
    out.error = String(e && e.message ? e.message : e);
    failed = true;
  }
  console.log(JSON.stringify(out));
}
process.exit(failed ? 1 : 0);
