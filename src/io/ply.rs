//! PLY files (ASCII and binary little/big endian): the generic element/property reader
//! shared by mesh frames and 3D Gaussian splatting files.

use super::IoError;
use std::path::Path;

/// Most elements accepted from one header, so a corrupt count cannot ask for gigabytes.
const MAX_ELEMENTS: usize = 50_000_000;

/// One element block of a PLY file: scalar properties as f64 columns, list properties
/// (faces) as index lists.
#[derive(Clone, Debug, Default)]
pub struct Element {
    /// Element name ("vertex", "face").
    pub name: String,
    /// Number of items.
    pub count: usize,
    /// Scalar property names, in file order.
    pub props: Vec<String>,
    /// values[item * props.len() + p].
    pub values: Vec<f64>,
    /// List properties per item (the first list property only, e.g. vertex_indices).
    pub lists: Vec<Vec<u32>>,
}

impl Element {
    /// Column index of a scalar property.
    pub fn col(&self, name: &str) -> Option<usize> {
        self.props.iter().position(|p| p == name)
    }
    /// Value of property column `c` for item `i`.
    pub fn get(&self, i: usize, c: usize) -> f64 {
        self.values[i * self.props.len() + c]
    }
}

#[derive(Clone, Copy, PartialEq)]
enum Format {
    Ascii,
    Le,
    Be,
}

#[derive(Clone)]
enum Prop {
    Scalar(&'static str),
    List(&'static str, &'static str),
}

fn ty(name: &str) -> Option<&'static str> {
    Some(match name {
        "char" | "int8" => "i8",
        "uchar" | "uint8" => "u8",
        "short" | "int16" => "i16",
        "ushort" | "uint16" => "u16",
        "int" | "int32" => "i32",
        "uint" | "uint32" => "u32",
        "float" | "float32" => "f32",
        "double" | "float64" => "f64",
        _ => return None,
    })
}

fn size(t: &str) -> usize {
    match t {
        "i8" | "u8" => 1,
        "i16" | "u16" => 2,
        "i32" | "u32" | "f32" => 4,
        _ => 8,
    }
}

/// Reads every element of a PLY file.
pub fn read(path: &Path) -> Result<Vec<Element>, IoError> {
    let bytes = std::fs::read(path).map_err(|e| IoError::os(path, e))?;
    parse(path, &bytes)
}

fn parse(path: &Path, bytes: &[u8]) -> Result<Vec<Element>, IoError> {
    let err = |place: String, p: String| IoError::format(path, place, p);
    let end = find(bytes, b"end_header").ok_or_else(|| {
        err(
            "header".into(),
            "no end_header line: not a PLY file or truncated".into(),
        )
    })?;
    let header =
        std::str::from_utf8(&bytes[..end]).map_err(|_| err("header".into(), "not text".into()))?;
    let mut body = end + "end_header".len();
    while body < bytes.len() && (bytes[body] == b'\r' || bytes[body] == b' ') {
        body += 1;
    }
    if bytes.get(body) == Some(&b'\n') {
        body += 1;
    }
    let mut lines = header.lines().enumerate();
    if lines.next().map(|(_, l)| l.trim()) != Some("ply") {
        return Err(err("line 1".into(), "does not start with \"ply\"".into()));
    }
    let mut format = None;
    let mut elems: Vec<(Element, Vec<Prop>)> = Vec::new();
    for (i, line) in lines {
        let place = format!("header line {}", i + 1);
        let w: Vec<&str> = line.split_whitespace().collect();
        match w.as_slice() {
            ["format", f, _] => {
                format = Some(match *f {
                    "ascii" => Format::Ascii,
                    "binary_little_endian" => Format::Le,
                    "binary_big_endian" => Format::Be,
                    _ => return Err(err(place, format!("unknown format {f}"))),
                })
            }
            ["element", name, count] => {
                let count: usize = count.parse().map_err(|_| {
                    err(
                        place.clone(),
                        format!("element count {count:?} is not a number"),
                    )
                })?;
                if count > MAX_ELEMENTS {
                    return Err(err(
                        place,
                        format!("{count} {name} elements is more than the {MAX_ELEMENTS} accepted"),
                    ));
                }
                elems.push((
                    Element {
                        name: name.to_string(),
                        count,
                        ..Element::default()
                    },
                    Vec::new(),
                ));
            }
            ["property", "list", ct, it, _name] => {
                let (Some(ct), Some(it)) = (ty(ct), ty(it)) else {
                    return Err(err(place, "unknown list property type".into()));
                };
                elems
                    .last_mut()
                    .ok_or_else(|| err(place.clone(), "property before any element".into()))?
                    .1
                    .push(Prop::List(ct, it));
            }
            ["property", t, name] => {
                let t = ty(t)
                    .ok_or_else(|| err(place.clone(), format!("unknown property type {t}")))?;
                let e = elems
                    .last_mut()
                    .ok_or_else(|| err(place.clone(), "property before any element".into()))?;
                e.0.props.push(name.to_string());
                e.1.push(Prop::Scalar(t));
            }
            ["comment", ..] | ["obj_info", ..] | [] => {}
            _ => return Err(err(place, format!("cannot read {line:?}"))),
        }
    }
    let format = format.ok_or_else(|| err("header".into(), "no format line".into()))?;
    let mut out = Vec::new();
    let data = &bytes[body..];
    let mut pos = 0usize;
    let text = if format == Format::Ascii {
        std::str::from_utf8(data).map_err(|_| err("body".into(), "not text".into()))?
    } else {
        ""
    };
    let mut tokens = text.split_ascii_whitespace();
    for (mut e, props) in elems {
        let scalar_bytes: usize = props
            .iter()
            .map(|p| if let Prop::Scalar(t) = p { size(t) } else { 0 })
            .sum();
        if format != Format::Ascii
            && props.iter().all(|p| matches!(p, Prop::Scalar(_)))
            && data.len() < pos + e.count * scalar_bytes
        {
            return Err(err(
                format!("{} element", e.name),
                format!(
                    "file ends early: {} items declared, room for {}",
                    e.count,
                    (data.len() - pos) / scalar_bytes.max(1)
                ),
            ));
        }
        // Every value takes at least one byte of the body, so a count the body cannot
        // hold reserves no more than the body's size.
        e.values
            .reserve((e.count * e.props.len()).min(data.len().saturating_sub(pos)));
        for item in 0..e.count {
            let place = || format!("{} {item}", e.name);
            let mut list_done = false;
            for p in &props {
                match p {
                    Prop::Scalar(t) => {
                        let v = if format == Format::Ascii {
                            next_num(&mut tokens).ok_or_else(|| {
                                err(place(), "missing or non-numeric value".into())
                            })?
                        } else {
                            read_bin(data, &mut pos, t, format)
                                .ok_or_else(|| err(place(), "file ends early".into()))?
                        };
                        e.values.push(v);
                    }
                    Prop::List(ct, it) => {
                        let n = if format == Format::Ascii {
                            next_num(&mut tokens)
                        } else {
                            read_bin(data, &mut pos, ct, format)
                        };
                        let n = n.ok_or_else(|| err(place(), "file ends early".into()))?;
                        if !(0.0..=1024.0).contains(&n) {
                            return Err(err(place(), format!("list of {n} entries")));
                        }
                        let mut list = Vec::with_capacity(n as usize);
                        for _ in 0..n as usize {
                            let v = if format == Format::Ascii {
                                next_num(&mut tokens)
                            } else {
                                read_bin(data, &mut pos, it, format)
                            };
                            let v = v.ok_or_else(|| err(place(), "file ends early".into()))?;
                            if !(v >= 0.0 && v.fract() == 0.0 && v <= u32::MAX as f64) {
                                return Err(err(
                                    place(),
                                    format!("index {v} is not a whole number in 0..2^32"),
                                ));
                            }
                            list.push(v as u32);
                        }
                        if !list_done {
                            e.lists.push(list);
                            list_done = true;
                        }
                    }
                }
            }
        }
        out.push(e);
    }
    // Data past the last declared element means the header's counts are wrong.
    let extra = if format == Format::Ascii {
        tokens.count()
    } else {
        data.len() - pos
    };
    if extra > 0 {
        let what = if format == Format::Ascii {
            "values"
        } else {
            "bytes"
        };
        return Err(err(
            "body".into(),
            format!("{extra} {what} past the last declared element (a header count is too small?)"),
        ));
    }
    Ok(out)
}

fn next_num<'a>(t: &mut impl Iterator<Item = &'a str>) -> Option<f64> {
    t.next()?.parse().ok()
}

fn read_bin(data: &[u8], pos: &mut usize, t: &str, f: Format) -> Option<f64> {
    let n = size(t);
    let b = data.get(*pos..*pos + n)?;
    *pos += n;
    let mut a = [0u8; 8];
    a[..n].copy_from_slice(b);
    if f == Format::Be {
        a[..n].reverse();
    }
    Some(match t {
        "i8" => a[0] as i8 as f64,
        "u8" => a[0] as f64,
        "i16" => i16::from_le_bytes([a[0], a[1]]) as f64,
        "u16" => u16::from_le_bytes([a[0], a[1]]) as f64,
        "i32" => i32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
        "u32" => u32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
        "f32" => f32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
        _ => f64::from_le_bytes(a),
    })
}

fn find(h: &[u8], n: &[u8]) -> Option<usize> {
    h.windows(n.len()).position(|w| w == n)
}

/// Writes a binary little-endian PLY with float vertex properties (in `props` order) and optional triangles.
pub fn write(
    path: &Path,
    props: &[&str],
    values: &[f32],
    faces: &[[u32; 3]],
) -> Result<(), IoError> {
    let n = if props.is_empty() {
        0
    } else {
        values.len() / props.len()
    };
    let mut out = format!("ply\nformat binary_little_endian 1.0\nelement vertex {n}\n");
    for p in props {
        out += &format!("property float {p}\n");
    }
    if !faces.is_empty() {
        out += &format!(
            "element face {}\nproperty list uchar int vertex_indices\n",
            faces.len()
        );
    }
    out += "end_header\n";
    let mut bytes = out.into_bytes();
    for v in values {
        bytes.extend(v.to_le_bytes());
    }
    for f in faces {
        bytes.push(3);
        for i in f {
            bytes.extend((*i as i32).to_le_bytes());
        }
    }
    super::write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ascii_and_binary_agree() {
        let ascii = b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 1 2\n3 4 5\n3 0 1 1\n";
        let a = parse(Path::new("a.ply"), ascii).unwrap();
        let d = std::env::temp_dir().join(format!("riggs-ply-{}.ply", std::process::id()));
        write(
            &d,
            &["x", "y", "z"],
            &[0.0, 1.0, 2.0, 3.0, 4.0, 5.0],
            &[[0, 1, 1]],
        )
        .unwrap();
        let b = read(&d).unwrap();
        std::fs::remove_file(&d).unwrap();
        assert_eq!(a[0].values, b[0].values);
        assert_eq!(a[1].lists, b[1].lists);
    }

    #[test]
    fn bad_headers_and_bodies() {
        for (bytes, needle) in [
            (&b"plx\nformat ascii 1.0\nend_header\n"[..], "does not start"),
            (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n", "end_header"),
            (b"ply\nformat ascii 1.0\nelement vertex 99999999999\nproperty float x\nend_header\n", "accepted"),
            (b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nend_header\n\0\0\0\0", "ends early"),
            (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\nabc\n", "non-numeric"),
            (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty quux x\nend_header\n", "unknown property type"),
            (b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n3 0 nan 1\n", "not a whole number"),
            (b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n3 0 1.5 1\n", "not a whole number"),
            (b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n3 0 -1 1\n", "not a whole number"),
            (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n2\n", "1 values past the last"),
            (b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\nend_header\n\0\0\0\0\0\0\0\0", "4 bytes past the last"),
        ] {
            let e = parse(Path::new("f.ply"), bytes).unwrap_err().to_string();
            assert!(e.contains("f.ply") && e.contains(needle), "{e}");
        }
    }
}
