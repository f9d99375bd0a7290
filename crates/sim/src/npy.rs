//! A reader for the NumPy `.npy` arrays of the BARN dataset (its grids, paths and metrics):
//! format versions 1–3, little-endian integers (`<i8`, `<i4`, `|u1`, `|i1`) and floats
//! (`<f8`, `<f4`), C order, any shape. Every problem is an error naming the file.

use crate::error::LoadError;
use std::path::Path;

/// An array read from a `.npy` file, as `f64` values in C order.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray {
    /// The shape.
    pub shape: Vec<usize>,
    /// The values, row-major.
    pub data: Vec<f64>,
}

/// The most elements an array may hold (the BARN files hold at most a few thousand).
pub const MAX_ELEMENTS: usize = 1 << 24;

/// Reads a `.npy` file.
pub fn read(path: &Path) -> Result<NpyArray, LoadError> {
    let bytes =
        std::fs::read(path).map_err(|e| LoadError::new(path, format!("cannot read: {e}")))?;
    parse(&bytes, path)
}

/// [`read`] on bytes already in memory (`path` names them in errors).
pub fn parse(bytes: &[u8], path: &Path) -> Result<NpyArray, LoadError> {
    let err = |m: String| LoadError::new(path, format!("not a usable .npy array: {m}"));
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(err("the file does not start with the .npy magic".into()));
    }
    let (header_len, start): (usize, usize) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(err(format!("format version {v} is not supported"))),
    };
    let end = start
        .checked_add(header_len)
        .filter(|&e| e <= bytes.len())
        .ok_or_else(|| err("the header runs past the end of the file".into()))?;
    let header = std::str::from_utf8(&bytes[start..end])
        .map_err(|_| err("the header is not text".into()))?;
    let descr =
        dict_value(header, "descr").ok_or_else(|| err("no `descr` in the header".into()))?;
    let fortran = dict_value(header, "fortran_order")
        .ok_or_else(|| err("no `fortran_order` in the header".into()))?;
    if fortran.trim() != "False" {
        return Err(err("Fortran-ordered arrays are not supported".into()));
    }
    let shape_text =
        dict_value(header, "shape").ok_or_else(|| err("no `shape` in the header".into()))?;
    let shape = parse_shape(shape_text).ok_or_else(|| err(format!("bad shape {shape_text}")))?;
    let n = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .filter(|&n| n <= MAX_ELEMENTS)
        .ok_or_else(|| err(format!("shape {shape_text} is too large")))?;
    let descr = descr.trim().trim_matches(|c| c == '\'' || c == '"');
    let width = match descr {
        "<i8" | "<f8" | "<u8" => 8,
        "<i4" | "<f4" | "<u4" => 4,
        "|u1" | "|i1" | "|b1" => 1,
        other => return Err(err(format!("element type `{other}` is not supported"))),
    };
    let body = &bytes[end..];
    if body.len() != n * width {
        return Err(err(format!(
            "shape {shape_text} of `{descr}` needs {} data bytes, the file has {}",
            n * width,
            body.len()
        )));
    }
    let data = body
        .chunks_exact(width)
        .map(|c| match descr {
            "<i8" => i64::from_le_bytes(c.try_into().expect("8 bytes")) as f64,
            "<u8" => u64::from_le_bytes(c.try_into().expect("8 bytes")) as f64,
            "<f8" => f64::from_le_bytes(c.try_into().expect("8 bytes")),
            "<i4" => f64::from(i32::from_le_bytes(c.try_into().expect("4 bytes"))),
            "<u4" => f64::from(u32::from_le_bytes(c.try_into().expect("4 bytes"))),
            "<f4" => f64::from(f32::from_le_bytes(c.try_into().expect("4 bytes"))),
            "|i1" => f64::from(c[0] as i8),
            _ => f64::from(c[0]),
        })
        .collect();
    Ok(NpyArray { shape, data })
}

/// The text of `key`'s value in the header's Python dict literal (up to the next top-level
/// comma or the closing brace).
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let at = header
        .find(&format!("'{key}'"))
        .or_else(|| header.find(&format!("\"{key}\"")))?;
    let rest = &header[at + key.len() + 2..];
    let rest = rest.trim_start().strip_prefix(':')?;
    let mut depth = 0i32;
    for (i, ch) in rest.char_indices() {
        match ch {
            '(' | '[' => depth += 1,
            ')' | ']' => depth -= 1,
            ',' | '}' if depth == 0 => return Some(&rest[..i]),
            _ => {}
        }
    }
    None
}

/// `(30, 30)`, `(5,)` or `()` as dimensions.
fn parse_shape(s: &str) -> Option<Vec<usize>> {
    let inner = s.trim().strip_prefix('(')?.strip_suffix(')')?;
    inner
        .split(',')
        .map(str::trim)
        .filter(|p| !p.is_empty())
        .map(|p| p.trim_end_matches('L').parse().ok())
        .collect()
}

/// The bytes of a version-1 `.npy` file holding `data` as `<i8` (`float: false`) or `<f8`
/// of `shape` (for tests, and for writing BARN-format files).
pub fn write(shape: &[usize], data: &[f64], float: bool) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_text = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    let mut header = format!(
        "{{'descr': '{}', 'fortran_order': False, 'shape': {shape_text}, }}",
        if float { "<f8" } else { "<i8" }
    );
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend((header.len() as u16).to_le_bytes());
    out.extend(header.as_bytes());
    for &v in data {
        if float {
            out.extend(v.to_le_bytes());
        } else {
            out.extend((v as i64).to_le_bytes());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_what_it_writes_and_refuses_damage() {
        let p = Path::new("x.npy");
        let a = write(&[2, 3], &[1.0, -2.0, 3.0, 4.0, 5.0, 6.0], false);
        assert_eq!(
            parse(&a, p).unwrap(),
            NpyArray {
                shape: vec![2, 3],
                data: vec![1.0, -2.0, 3.0, 4.0, 5.0, 6.0]
            }
        );
        let f = write(&[2], &[0.5, 1e-300], true);
        assert_eq!(parse(&f, p).unwrap().data, vec![0.5, 1e-300]);
        // Truncated data, a bad magic, a Fortran array.
        let e = parse(&a[..a.len() - 3], p).unwrap_err();
        assert!(e.to_string().contains("needs 48 data bytes"), "{e}");
        assert!(parse(b"hello world!", p).is_err());
        let mut fortran = a.clone();
        let i = fortran.windows(5).position(|w| w == b"False").unwrap();
        fortran[i..i + 5].copy_from_slice(b"True ");
        let e = parse(&fortran, p).unwrap_err();
        assert!(
            e.to_string().starts_with("x.npy: ") && e.to_string().contains("Fortran"),
            "{e}"
        );
    }
}
