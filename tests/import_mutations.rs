//! No upload may panic the importer: deterministic mutations (byte flips,
//! truncations, spliced runs) of every shared glTF sample and of small OBJ and
//! OFF files must each import cleanly or fail with an `ImportError`; whatever
//! imports must also export.

use deformd::mesh::io::{Asset, ExportFormat, Format};

mod common;

/// xorshift64*: a fixed sequence, so a failure reproduces.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

fn mutate(input: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut b = input.to_vec();
    match rng.below(4) {
        0 => {
            for _ in 0..1 + rng.below(8) {
                let i = rng.below(b.len());
                b[i] = rng.next() as u8;
            }
        }
        1 => b.truncate(rng.below(b.len())),
        2 => {
            // A digit run replaced by a large number (counts, offsets, indices).
            let i = rng.below(b.len());
            let big = ["4294967295", "99999999999", "-1", "1e308", "65535"][rng.below(5)];
            b.splice(i..(i + 1).min(b.len()), big.bytes());
        }
        _ => {
            let (i, j) = (rng.below(b.len()), rng.below(b.len()));
            let (lo, hi) = (i.min(j), i.max(j).min(i.min(j) + 64));
            let run = b[lo..hi].to_vec();
            let at = rng.below(b.len());
            b.splice(at..at, run);
        }
    }
    b
}

fn survive(name: &str, bytes: &[u8], format: Format, rounds: usize) {
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15 ^ name.len() as u64);
    let mut imported = 0;
    for _ in 0..rounds {
        let m = mutate(bytes, &mut rng);
        if let Ok(asset) = Asset::import(&m, format, 100_000) {
            imported += 1;
            let rest = asset.mesh().positions.clone();
            for f in [ExportFormat::Glb, ExportFormat::Gltf] {
                assert!(asset.export(&rest, f).is_ok(), "{name}: export failed");
            }
        }
    }
    // Some mutations hit bytes that do not matter; the rest must be refused.
    assert!(imported < rounds, "{name}: every mutation imported");
}

#[test]
fn mutated_gltf_samples_never_panic() {
    for entry in std::fs::read_dir(common::data_path("gltf")).unwrap() {
        let path = entry.unwrap().path();
        let format = match path.extension().and_then(|e| e.to_str()) {
            Some("glb") => Format::Glb,
            Some("gltf") => Format::Gltf,
            _ => continue,
        };
        let bytes = std::fs::read(&path).unwrap();
        survive(&path.display().to_string(), &bytes, format, 1500);
    }
}

#[test]
fn mutated_obj_and_off_never_panic() {
    let obj = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 3/3 2/2\nf 1/1 2/2 4/3\nf 1 4 3\nf 2 3 4\n";
    let off = b"OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n";
    survive("obj", obj, Format::Obj, 20_000);
    survive("off", off, Format::Off, 20_000);
}
