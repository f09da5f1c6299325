//! Wavefront OBJ import.
//!
//! Reads `v x y z [w]` (extra numbers such as vertex colours are ignored),
//! `vt u [v [w]]`, and `f` with corners `a`, `a/b`, `a/b/c` or `a//c`
//! (1-based, or negative = relative to the last vertex read). Polygons are
//! fan-triangulated `(c0, ci, ci+1)`. `vn`, `vp`, `o`, `g`, `s`, `l`, `p`,
//! `usemtl`, `mtllib`, comments and unknown statements are ignored.
//!
//! A hand-written scanner over bytes (one pass, no regex, no per-line
//! allocation): bunny.obj (2.4 MB) parses in a few milliseconds in release.

use super::{ImportError, Surface};

const FORMAT: &str = "OBJ";

fn syntax(line: usize, message: impl Into<String>) -> ImportError {
    ImportError::Syntax {
        format: FORMAT,
        line,
        message: message.into(),
    }
}

/// Lines of `bytes` as `(1-based line number, content)` with `\r` and any
/// `#` comment removed.
pub(crate) fn lines(bytes: &[u8]) -> impl Iterator<Item = (usize, &[u8])> {
    bytes.split(|&b| b == b'\n').enumerate().map(|(i, l)| {
        let l = match l.iter().position(|&b| b == b'#') {
            Some(p) => &l[..p],
            None => l,
        };
        let l = l.strip_suffix(b"\r").unwrap_or(l);
        (i + 1, l)
    })
}

/// Whitespace-separated tokens of a line.
pub(crate) fn tokens(line: &[u8]) -> impl Iterator<Item = &[u8]> {
    line.split(|b| b.is_ascii_whitespace())
        .filter(|t| !t.is_empty())
}

/// A token as an f64 (any Rust float syntax; may be non-finite).
pub(crate) fn parse_f64(tok: &[u8]) -> Option<f64> {
    std::str::from_utf8(tok).ok()?.parse::<f64>().ok()
}

/// A token as a signed integer: optional sign then decimal digits.
pub(crate) fn parse_int(tok: &[u8]) -> Option<i64> {
    let (neg, digits) = match tok.first()? {
        b'-' => (true, &tok[1..]),
        b'+' => (false, &tok[1..]),
        _ => (false, tok),
    };
    if digits.is_empty() {
        return None;
    }
    let mut v: i64 = 0;
    for &d in digits {
        if !d.is_ascii_digit() {
            return None;
        }
        v = v.checked_mul(10)?.checked_add((d - b'0') as i64)?;
    }
    Some(if neg { -v } else { v })
}

/// Printable form of a token for error messages (lossy, truncated).
pub(crate) fn show(tok: &[u8]) -> String {
    let s = String::from_utf8_lossy(&tok[..tok.len().min(40)]).into_owned();
    if tok.len() > 40 {
        s + "..."
    } else {
        s
    }
}

/// Resolve an OBJ index (1-based, or negative relative to `count` elements
/// read so far) to a 0-based index, checking its range.
fn resolve(tok: &[u8], count: usize, what: &str, line: usize) -> Result<u32, ImportError> {
    let i =
        parse_int(tok).ok_or_else(|| syntax(line, format!("bad {what} index '{}'", show(tok))))?;
    let idx = if i > 0 {
        (i - 1) as u64
    } else if i < 0 {
        let back = i.unsigned_abs();
        if back > count as u64 {
            return Err(syntax(
                line,
                format!("{what} index {i} is out of range ({count} defined so far)"),
            ));
        }
        count as u64 - back
    } else {
        return Err(syntax(
            line,
            format!("{what} index 0 is invalid (OBJ indices start at 1)"),
        ));
    };
    if idx >= count as u64 {
        return Err(syntax(
            line,
            format!("{what} index {i} is out of range ({count} defined so far)"),
        ));
    }
    // count <= u32::MAX is enforced when elements are read.
    Ok(idx as u32)
}

/// Parse an OBJ file into a [`Surface`]: #P positions in file order, #T
/// fan-triangulated faces, and texture coordinates (`[u, 1 − v]`) with
/// per-corner indices when every face corner has one.
///
/// Errors: [`ImportError::Syntax`] with the 1-based line number for malformed
/// numbers, non-finite coordinates, out-of-range or zero indices and faces with
/// fewer than 3 corners; [`ImportError::NoTriangles`] when there is no face.
pub fn read_obj(bytes: &[u8]) -> Result<Surface, ImportError> {
    let mut positions: Vec<[f64; 3]> = Vec::with_capacity(bytes.len() / 64);
    let mut triangles: Vec<[u32; 3]> = Vec::with_capacity(bytes.len() / 32);
    let mut texcoords: Vec<[f32; 2]> = Vec::new();
    let mut tri_tex: Vec<[u32; 3]> = Vec::new();
    let mut all_corners_textured = true;
    let mut corners: Vec<(u32, Option<u32>)> = Vec::with_capacity(8);

    for (ln, line) in lines(bytes) {
        let mut toks = tokens(line);
        let Some(key) = toks.next() else { continue };
        match key {
            b"v" => {
                let mut p = [0.0f64; 3];
                for (k, c) in p.iter_mut().enumerate() {
                    let tok = toks.next().ok_or_else(|| {
                        syntax(ln, format!("vertex has {k} coordinates; expected 3"))
                    })?;
                    let x = parse_f64(tok)
                        .ok_or_else(|| syntax(ln, format!("bad coordinate '{}'", show(tok))))?;
                    if !x.is_finite() {
                        return Err(syntax(ln, format!("non-finite coordinate '{}'", show(tok))));
                    }
                    *c = x;
                }
                if positions.len() >= u32::MAX as usize {
                    return Err(syntax(ln, "too many vertices"));
                }
                positions.push(p);
            }
            b"vt" => {
                let mut uv = [0.0f64; 2];
                let u = toks
                    .next()
                    .ok_or_else(|| syntax(ln, "texture coordinate without u"))?;
                let v = toks.next();
                for (k, tok) in [Some(u), v].into_iter().enumerate() {
                    let Some(tok) = tok else { continue };
                    let x = parse_f64(tok).ok_or_else(|| {
                        syntax(ln, format!("bad texture coordinate '{}'", show(tok)))
                    })?;
                    uv[k] = x;
                }
                let t = [uv[0] as f32, (1.0 - uv[1]) as f32];
                if !(t[0].is_finite() && t[1].is_finite()) {
                    return Err(syntax(ln, "non-finite texture coordinate"));
                }
                if texcoords.len() >= u32::MAX as usize {
                    return Err(syntax(ln, "too many texture coordinates"));
                }
                texcoords.push(t);
            }
            b"f" => {
                corners.clear();
                for tok in toks {
                    let mut parts = tok.split(|&b| b == b'/');
                    let v = parts.next().unwrap_or_default();
                    let vt = parts.next();
                    let _vn = parts.next();
                    if parts.next().is_some() {
                        return Err(syntax(ln, format!("bad face corner '{}'", show(tok))));
                    }
                    let v = resolve(v, positions.len(), "vertex", ln)?;
                    let vt = match vt {
                        Some(t) if !t.is_empty() => {
                            Some(resolve(t, texcoords.len(), "texture coordinate", ln)?)
                        }
                        _ => None,
                    };
                    corners.push((v, vt));
                }
                if corners.len() < 3 {
                    return Err(syntax(
                        ln,
                        format!("face has {} corners; at least 3 are needed", corners.len()),
                    ));
                }
                let c0 = corners[0];
                for w in corners[1..].windows(2) {
                    let (c1, c2) = (w[0], w[1]);
                    triangles.push([c0.0, c1.0, c2.0]);
                    if all_corners_textured {
                        match (c0.1, c1.1, c2.1) {
                            (Some(a), Some(b), Some(c)) => tri_tex.push([a, b, c]),
                            _ => {
                                all_corners_textured = false;
                                tri_tex = Vec::new();
                            }
                        }
                    }
                }
            }
            _ => {}
        }
    }
    if triangles.is_empty() {
        return Err(ImportError::NoTriangles);
    }
    Ok(Surface {
        positions,
        triangles,
        texcoords,
        triangle_texcoords: all_corners_textured.then_some(tri_tex),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err_line(r: Result<Surface, ImportError>) -> (usize, String) {
        match r {
            Err(ImportError::Syntax {
                format,
                line,
                message,
            }) => {
                assert_eq!(format, "OBJ");
                (line, message)
            }
            other => panic!("expected a syntax error, got {other:?}"),
        }
    }

    #[test]
    fn reads_all_corner_forms_and_fans_polygons() {
        let src =
            b"# quad and triangle\r\no thing\nv 0 0 0\nv 1 0 0 1.0\nv 1 1 0\nv 0 1 0 0.5 0.5 0.5\n\
vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\ng a\ns off\nusemtl m\n\
f 1/1/1 2/2/1 3/3/1 4/4/1\nf -4/-4 -2/-2 -1/-1\n";
        let s = read_obj(src).unwrap();
        assert_eq!(s.positions.len(), 4);
        assert_eq!(s.positions[1], [1.0, 0.0, 0.0]);
        assert_eq!(s.triangles, vec![[0, 1, 2], [0, 2, 3], [0, 2, 3]]);
        assert_eq!(s.texcoords[0], [0.0, 1.0]);
        assert_eq!(s.texcoords[2], [1.0, 0.0]);
        assert_eq!(
            s.triangle_texcoords,
            Some(vec![[0, 1, 2], [0, 2, 3], [0, 2, 3]])
        );
    }

    #[test]
    fn texcoords_only_when_every_corner_has_one() {
        let s =
            read_obj(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1\nf 1//1 2 3\n").unwrap();
        assert_eq!(s.triangles.len(), 2);
        assert_eq!(s.texcoords.len(), 1);
        assert_eq!(s.triangle_texcoords, None);
        let s = read_obj(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
        assert!(s.texcoords.is_empty());
        assert_eq!(s.triangle_texcoords, None);
    }

    #[test]
    fn errors_name_the_line() {
        let base = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
        let cases = [
            ("f 1 2 4\n", "out of range"),
            ("f 1 2 0\n", "index 0"),
            ("f 1 2 -4\n", "out of range"),
            ("f 1 2\n", "corners"),
            ("f 1 2 x\n", "bad vertex index"),
            ("f 1/2 2 3\n", "texture coordinate index"),
            ("f 1/1/1/1 2 3\n", "bad face corner"),
            ("v 1 nan 0\n", "non-finite"),
            ("v 1 inf 0\n", "non-finite"),
            ("v 1 2\n", "expected 3"),
            ("v 1 2 z\n", "bad coordinate"),
            ("vt q\n", "bad texture coordinate"),
            ("vt 1e300 0\n", "non-finite"),
        ];
        for (bad, what) in cases {
            let src = format!("{base}# comment\n{bad}f 1 2 3\n");
            let (line, msg) = err_line(read_obj(src.as_bytes()));
            assert_eq!(line, 5, "{bad:?}: {msg}");
            assert!(msg.contains(what), "{bad:?}: {msg}");
        }
    }

    #[test]
    fn no_faces() {
        assert_eq!(read_obj(b"v 0 0 0\n"), Err(ImportError::NoTriangles));
        assert_eq!(read_obj(b""), Err(ImportError::NoTriangles));
        assert_eq!(
            read_obj(&[0xff, 0xfe, 0x00, 0x81]),
            Err(ImportError::NoTriangles)
        );
    }

    #[test]
    fn integers() {
        assert_eq!(parse_int(b"-12"), Some(-12));
        assert_eq!(parse_int(b"+7"), Some(7));
        assert_eq!(parse_int(b"-"), None);
        assert_eq!(parse_int(b"1.0"), None);
        assert_eq!(parse_int(b"99999999999999999999999"), None);
    }
}
