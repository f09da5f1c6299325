//! Rules of glTF 2.0 that the `gltf` crate does not check and the importer
//! relies on; each refusal names the JSON pointer at fault:
//! the asset version (`/asset/version`, `/asset/minVersion`), the node
//! hierarchy being a forest (`/nodes/n/children/k`), index counts that make
//! whole triangles (`/accessors/a/count`), and sparse indices in range and
//! strictly increasing (`/accessors/a/sparse/indices`).

use gltf::mesh::Mode;
use serde_json::Value;

use super::error::ImportError;

fn invalid(message: String, pointer: String) -> ImportError {
    ImportError::Invalid { message, pointer }
}

/// `major.minor` of a glTF version string (`^[0-9]+\.[0-9]+$`).
fn version(s: &str) -> Option<(u64, u64)> {
    let (a, b) = s.split_once('.')?;
    let digits = |t: &str| !t.is_empty() && t.bytes().all(|c| c.is_ascii_digit());
    if !digits(a) || !digits(b) {
        return None;
    }
    Some((a.parse().ok()?, b.parse().ok()?))
}

/// `asset.version` must be 2.x and `asset.minVersion`, when given, at most
/// 2.0 (what this reader implements) and at most `version`. A document
/// without a string `asset.version` is left to the parser, which refuses it.
pub(crate) fn check_asset(v: &Value) -> Result<(), ImportError> {
    let Some(given) = v.pointer("/asset/version").and_then(Value::as_str) else {
        return Ok(());
    };
    let at = || "/asset/version".to_string();
    let ver = version(given)
        .ok_or_else(|| invalid(format!("asset.version {given:?} is not MAJOR.MINOR"), at()))?;
    if ver.0 != 2 {
        return Err(ImportError::UnsupportedAt {
            message: format!("glTF version {given} (only glTF 2.x is read)"),
            pointer: at(),
        });
    }
    if let Some(min) = v.get("asset").and_then(|a| a.get("minVersion")) {
        let at = || "/asset/minVersion".to_string();
        let text = min.as_str().unwrap_or_default();
        let m = version(text)
            .ok_or_else(|| invalid(format!("asset.minVersion {min} is not MAJOR.MINOR"), at()))?;
        if m > (2, 0) {
            return Err(ImportError::UnsupportedAt {
                message: format!("the asset needs glTF {text} (this reader implements 2.0)"),
                pointer: at(),
            });
        }
        if m > ver {
            return Err(invalid(
                format!("asset.minVersion {text} is above asset.version {given}"),
                at(),
            ));
        }
    }
    Ok(())
}

/// The node hierarchy must be a forest: no node listed as a child twice
/// (by two parents, or twice by one) and no node its own descendant.
/// Children indices out of range are left to the parser's validation.
pub(crate) fn check_node_forest(v: &Value) -> Result<(), ImportError> {
    let nodes = v
        .get("nodes")
        .and_then(Value::as_array)
        .map(Vec::as_slice)
        .unwrap_or_default();
    let mut parent: Vec<Option<usize>> = vec![None; nodes.len()];
    for (p, node) in nodes.iter().enumerate() {
        let children = node.get("children").and_then(Value::as_array);
        for (k, c) in children.into_iter().flatten().enumerate() {
            let Some(c) = c.as_u64().map(|c| c as usize).filter(|&c| c < nodes.len()) else {
                continue;
            };
            let at = format!("/nodes/{p}/children/{k}");
            if c == p {
                return Err(invalid(format!("node {p} is its own child"), at));
            }
            if let Some(first) = parent[c] {
                return Err(invalid(
                    format!("node {c} is a child of node {first} and again of node {p}; the node hierarchy must be a forest"),
                    at,
                ));
            }
            parent[c] = Some(p);
        }
    }
    // Every node has at most one parent now: a cycle is a parent chain that
    // comes back to where it started. Each chain is walked once.
    let mut state = vec![0u8; nodes.len()]; // 0 new, 1 on the current chain, 2 done
    for start in 0..nodes.len() {
        let mut chain = Vec::new();
        let mut n = Some(start);
        while let Some(i) = n {
            match state[i] {
                2 => break,
                1 => {
                    let p = parent[i].unwrap_or(i);
                    let k = child_slot(&nodes[p], i);
                    return Err(invalid(
                        format!("node {i} is its own descendant (a cycle in the node hierarchy)"),
                        format!("/nodes/{p}/children/{k}"),
                    ));
                }
                _ => {
                    state[i] = 1;
                    chain.push(i);
                    n = parent[i];
                }
            }
        }
        for i in chain {
            state[i] = 2;
        }
    }
    Ok(())
}

/// Position of `child` in `node.children`.
fn child_slot(node: &Value, child: usize) -> usize {
    node.get("children")
        .and_then(Value::as_array)
        .and_then(|c| c.iter().position(|x| x.as_u64() == Some(child as u64)))
        .unwrap_or(0)
}

/// A primitive's index count (or vertex count, without indices) must make
/// whole triangles: a multiple of 3 for TRIANGLES, at least 3 for strips and
/// fans. `accessor` is the accessor whose count it is.
pub(crate) fn check_index_count(
    mode: Mode,
    count: usize,
    accessor: usize,
) -> Result<(), ImportError> {
    let bad = match mode {
        Mode::Triangles => !count.is_multiple_of(3),
        Mode::TriangleStrip | Mode::TriangleFan => count < 3,
        _ => false,
    };
    if bad {
        let rule = match mode {
            Mode::Triangles => "a multiple of 3 for TRIANGLES",
            _ => "at least 3 for a triangle strip or fan",
        };
        return Err(invalid(
            format!("accessor {accessor} has count {count}; it must be {rule}"),
            format!("/accessors/{accessor}/count"),
        ));
    }
    Ok(())
}

/// Sparse indices must be below the accessor's count and strictly
/// increasing (glTF 2.0 §3.6.2.3). The caller has checked that the index
/// data lies inside its buffer.
pub(crate) fn check_sparse_indices(
    acc: &gltf::Accessor,
    buffers: &[Vec<u8>],
) -> Result<(), ImportError> {
    let Some(sparse) = acc.sparse() else {
        return Ok(());
    };
    let ix = sparse.indices();
    let view = ix.view();
    let size = ix.index_type().size();
    let stride = view.stride().unwrap_or(size);
    let Some(data) = buffers.get(view.buffer().index()) else {
        return Ok(());
    };
    let i = acc.index();
    let at = format!("/accessors/{i}/sparse/indices");
    let mut previous: Option<u64> = None;
    for k in 0..sparse.count() {
        let start = view.offset() + ix.offset() + k * stride;
        let Some(b) = data.get(start..start + size) else {
            return Err(invalid(
                format!("sparse index {k} of accessor {i} is outside its buffer"),
                at,
            ));
        };
        let value = b
            .iter()
            .rev()
            .fold(0u64, |acc, &byte| (acc << 8) | u64::from(byte));
        if value >= acc.count() as u64 {
            return Err(invalid(
                format!(
                    "sparse index {k} of accessor {i} is {value}; the accessor has {} elements",
                    acc.count()
                ),
                at,
            ));
        }
        if previous.is_some_and(|p| value <= p) {
            return Err(invalid(
                format!("sparse indices of accessor {i} are not strictly increasing (index {k} is {value})"),
                at,
            ));
        }
        previous = Some(value);
    }
    Ok(())
}
