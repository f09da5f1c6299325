//! OFF import (Object File Format, as written by Geomview, libigl, CGAL, ...).
//!
//! Layout: a header `OFF` (or a variant `[ST][C][N][4][n]OFF`), the counts
//! `#V #F [#E]` (on the header line or the next one), one vertex per line
//! `x y z ...` (trailing numbers such as normals, colours or texture coordinates
//! are ignored; `4OFF` vertices are homogeneous and divided by w), then one
//! face per line `k i1 .. ik ...` (0-based, fan-triangulated, trailing colour
//! values ignored). `#` starts a comment; blank lines are skipped. A file that
//! starts directly with the counts is accepted too. Binary OFF is refused.

use super::obj::{lines, parse_f64, parse_int, show, tokens};
use super::{ImportError, Surface};

const FORMAT: &str = "OFF";

fn syntax(line: usize, message: impl Into<String>) -> ImportError {
    ImportError::Syntax {
        format: FORMAT,
        line,
        message: message.into(),
    }
}

/// Number of coordinates per vertex for an OFF header keyword, `None` when the
/// token is not an OFF header. `nOFF` needs its dimension from the next token
/// (`Some(0)`).
fn header_dimension(tok: &[u8]) -> Option<usize> {
    let prefix = tok.strip_suffix(b"OFF")?;
    if !prefix.iter().all(|b| b"STCN4n".contains(b)) {
        return None;
    }
    if prefix.contains(&b'n') {
        Some(0)
    } else if prefix.contains(&b'4') {
        Some(4)
    } else {
        Some(3)
    }
}

fn count(tok: Option<&[u8]>, what: &str, line: usize) -> Result<usize, ImportError> {
    let tok = tok.ok_or_else(|| syntax(line, format!("missing {what} count")))?;
    match parse_int(tok) {
        Some(n) if n >= 0 && n <= u32::MAX as i64 => Ok(n as usize),
        _ => Err(syntax(line, format!("bad {what} count '{}'", show(tok)))),
    }
}

/// Parse an OFF file into a [`Surface`] (#P positions in file order, #T
/// fan-triangulated faces, no texture coordinates).
///
/// Errors: [`ImportError::Syntax`] with the 1-based line number for a bad
/// header or counts, malformed or non-finite coordinates, out-of-range indices,
/// faces with fewer than 3 corners and a file that ends early;
/// [`ImportError::Unsupported`] for binary OFF and dimensions other than 3;
/// [`ImportError::NoTriangles`] when there is no face.
pub fn read_off(bytes: &[u8]) -> Result<Surface, ImportError> {
    let mut it = lines(bytes).filter(|(_, l)| tokens(l).next().is_some());
    let header = read_header(&mut it)?;
    // Capacities bounded by the file size, whatever the counts claim.
    let cap = bytes.len() / 8 + 1;
    let (positions, last_line) = read_vertices(&mut it, &header, cap)?;
    let triangles = read_faces(&mut it, &header, last_line, cap)?;
    if triangles.is_empty() {
        return Err(ImportError::NoTriangles);
    }
    Ok(Surface {
        positions,
        triangles,
        texcoords: Vec::new(),
        triangle_texcoords: None,
    })
}

/// What the header and counts say.
struct Header {
    /// Coordinates per vertex line (3, or 4 for homogeneous `4OFF`).
    dim: usize,
    vertices: usize,
    faces: usize,
    /// Line of the counts.
    line: usize,
}

/// The header keyword (optional) and the counts `#V #F [#E]`, on the header
/// line or the next non-blank one.
fn read_header<'a>(
    it: &mut impl Iterator<Item = (usize, &'a [u8])>,
) -> Result<Header, ImportError> {
    let (ln, first) = it.next().ok_or_else(|| syntax(1, "empty file"))?;
    let mut toks = tokens(first).peekable();
    let mut dim = 3usize;
    let head = toks.peek().copied().unwrap_or_default();
    let mut counts_line = (ln, first);
    if let Some(d) = header_dimension(head) {
        toks.next();
        dim = d;
        if dim == 0 {
            let n = toks
                .next()
                .and_then(parse_int)
                .ok_or_else(|| syntax(ln, "nOFF header without a dimension"))?;
            if n != 3 {
                return Err(ImportError::Unsupported(format!(
                    "OFF with dimension {n} (only 3 is supported)"
                )));
            }
            dim = 3;
        }
        if toks.peek() == Some(&&b"BINARY"[..]) {
            return Err(ImportError::Unsupported("binary OFF".into()));
        }
        if toks.peek().is_none() {
            counts_line = it
                .next()
                .ok_or_else(|| syntax(ln + 1, "missing vertex and face counts"))?;
        }
    } else if parse_int(head).is_none() {
        return Err(syntax(
            ln,
            format!("expected an OFF header, found '{}'", show(head)),
        ));
    }
    let (cl, cline) = counts_line;
    if cl != ln {
        toks = tokens(cline).peekable();
    }
    Ok(Header {
        dim,
        vertices: count(toks.next(), "vertex", cl)?,
        faces: count(toks.next(), "face", cl)?,
        line: cl,
    })
}

/// The `header.vertices` vertex lines, and the line of the last one (the
/// counts line when there is none).
fn read_vertices<'a>(
    it: &mut impl Iterator<Item = (usize, &'a [u8])>,
    header: &Header,
    cap: usize,
) -> Result<(Vec<[f64; 3]>, usize), ImportError> {
    let (nv, dim) = (header.vertices, header.dim);
    let mut positions = Vec::with_capacity(nv.min(cap));
    let mut last_line = header.line;
    for k in 0..nv {
        let (ln, l) = it.next().ok_or_else(|| {
            syntax(
                last_line + 1,
                format!("file ends after {k} of {nv} vertices"),
            )
        })?;
        last_line = ln;
        let mut c = [0.0f64; 4];
        let mut vt = tokens(l);
        for (j, x) in c.iter_mut().take(dim).enumerate() {
            let tok = vt
                .next()
                .ok_or_else(|| syntax(ln, format!("vertex has {j} coordinates; expected {dim}")))?;
            *x = parse_f64(tok)
                .ok_or_else(|| syntax(ln, format!("bad coordinate '{}'", show(tok))))?;
        }
        let p = if dim == 4 {
            [c[0] / c[3], c[1] / c[3], c[2] / c[3]]
        } else {
            [c[0], c[1], c[2]]
        };
        if !p.iter().all(|x| x.is_finite()) {
            return Err(syntax(ln, "non-finite coordinate"));
        }
        positions.push(p);
    }
    Ok((positions, last_line))
}

/// The `header.faces` face lines after line `after`, fan-triangulated.
fn read_faces<'a>(
    it: &mut impl Iterator<Item = (usize, &'a [u8])>,
    header: &Header,
    after: usize,
    cap: usize,
) -> Result<Vec<[u32; 3]>, ImportError> {
    let (nv, nf) = (header.vertices, header.faces);
    let mut triangles = Vec::with_capacity(nf.min(cap));
    let mut corners: Vec<u32> = Vec::with_capacity(8);
    let mut last_line = after;
    for k in 0..nf {
        let (ln, l) = it
            .next()
            .ok_or_else(|| syntax(last_line + 1, format!("file ends after {k} of {nf} faces")))?;
        last_line = ln;
        let mut ft = tokens(l);
        let n = ft
            .next()
            .and_then(parse_int)
            .ok_or_else(|| syntax(ln, "bad face corner count"))?;
        if n < 3 {
            return Err(syntax(
                ln,
                format!("face has {n} corners; at least 3 are needed"),
            ));
        }
        corners.clear();
        for _ in 0..n {
            let tok = ft.next().ok_or_else(|| {
                syntax(
                    ln,
                    format!("face lists {} of {n} vertex indices", corners.len()),
                )
            })?;
            let i = parse_int(tok)
                .ok_or_else(|| syntax(ln, format!("bad vertex index '{}'", show(tok))))?;
            if i < 0 || i as u64 >= nv as u64 {
                return Err(syntax(
                    ln,
                    format!("vertex index {i} is out of range ({nv} vertices)"),
                ));
            }
            corners.push(i as u32);
        }
        for w in corners[1..].windows(2) {
            triangles.push([corners[0], w[0], w[1]]);
        }
    }
    Ok(triangles)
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
                assert_eq!(format, "OFF");
                (line, message)
            }
            other => panic!("expected a syntax error, got {other:?}"),
        }
    }

    const SQUARE: &str = "OFF\n# a square\n4 1 4\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n";

    #[test]
    fn reads_square_and_variants() {
        let s = read_off(SQUARE.as_bytes()).unwrap();
        assert_eq!(s.positions.len(), 4);
        assert_eq!(s.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        // Counts on the header line, colours after vertices and faces, CRLF.
        let c = "COFF 3 1 0\r\n0 0 0 255 0 0 255\r\n1 0 0 0 255 0 255\r\n0 1 0 0 0 255 255\r\n3 0 1 2 0.5 0.5 0.5\r\n";
        let s = read_off(c.as_bytes()).unwrap();
        assert_eq!(s.positions[1], [1.0, 0.0, 0.0]);
        assert_eq!(s.triangles, vec![[0, 1, 2]]);
        let n = "NOFF\n3 1 0\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n3 0 1 2\n";
        assert_eq!(read_off(n.as_bytes()).unwrap().triangles.len(), 1);
        let h = "4OFF\n3 1 0\n0 0 0 2\n2 0 0 2\n0 4 0 2\n3 0 1 2\n";
        assert_eq!(
            read_off(h.as_bytes()).unwrap().positions[2],
            [0.0, 2.0, 0.0]
        );
        let bare = "3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
        assert_eq!(read_off(bare.as_bytes()).unwrap().triangles.len(), 1);
    }

    #[test]
    fn errors_name_the_line() {
        let cases = [
            (
                "OFF\n4 1 4\n0 0 0\n1 0 0\n1 nan 0\n0 1 0\n4 0 1 2 3\n",
                5,
                "non-finite",
            ),
            (
                "OFF\n4 1 4\n0 0 0\n1 0 0\n1 1\n0 1 0\n4 0 1 2 3\n",
                5,
                "expected 3",
            ),
            (
                "OFF\n4 1 4\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 4\n",
                7,
                "out of range",
            ),
            (
                "OFF\n4 1 4\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n2 0 1\n",
                7,
                "corners",
            ),
            (
                "OFF\n4 1 4\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2\n",
                7,
                "indices",
            ),
            (
                "OFF\n4 2 4\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n",
                8,
                "ends after 1 of 2",
            ),
            ("OFF\n4 1 4\n0 0 0\n1 0 0\n", 5, "ends after 2 of 4"),
            ("OFF\nx 1 4\n", 2, "bad vertex count"),
            ("PLY\n", 1, "header"),
        ];
        for (src, line, what) in cases {
            let (l, msg) = err_line(read_off(src.as_bytes()));
            assert_eq!(l, line, "{src:?}: {msg}");
            assert!(msg.contains(what), "{src:?}: {msg}");
        }
        assert!(matches!(
            read_off(b"OFF BINARY\n"),
            Err(ImportError::Unsupported(_))
        ));
        assert_eq!(
            read_off(b"OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n"),
            Err(ImportError::NoTriangles)
        );
        assert!(read_off(b"").is_err());
        assert!(read_off(b"OFF\n4000000000 1 0\n").is_err());
    }
}
