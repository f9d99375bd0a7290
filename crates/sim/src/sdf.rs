//! A lenient reader for Gazebo world files (SDF text).
//!
//! DynaBARN's world files are not well-formed XML: their wall models carry `<pose frame=>`
//! (an attribute without a value) and a stray `\` between tags. Gazebo's TinyXML-based parser
//! accepts both, so this reader does too: it tokenises tags loosely, treats a valueless
//! attribute as empty, and ignores stray text. It is strict about what matters: every element
//! must be closed by a matching tag, so a truncated or mangled file is an error that names the
//! element and line, never a silently shorter world.

use std::fmt;

/// One element of the document tree.
#[derive(Debug, Clone, PartialEq)]
pub struct Element {
    /// Tag name.
    pub name: String,
    /// Attributes in document order (a valueless attribute has an empty value).
    pub attrs: Vec<(String, String)>,
    /// Child elements.
    pub children: Vec<Element>,
    /// Concatenated text directly inside this element, trimmed.
    pub text: String,
    /// 1-based line of the opening tag.
    pub line: usize,
}

impl Element {
    /// The value of attribute `key`, if present.
    pub fn attr(&self, key: &str) -> Option<&str> {
        self.attrs
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// The first child named `name`.
    pub fn child(&self, name: &str) -> Option<&Element> {
        self.children.iter().find(|c| c.name == name)
    }

    /// All children named `name`.
    pub fn children_named<'a>(&'a self, name: &'a str) -> impl Iterator<Item = &'a Element> + 'a {
        self.children.iter().filter(move |c| c.name == name)
    }

    /// The first descendant (depth first, document order) named `name`.
    pub fn find(&self, name: &str) -> Option<&Element> {
        for c in &self.children {
            if c.name == name {
                return Some(c);
            }
            if let Some(f) = c.find(name) {
                return Some(f);
            }
        }
        None
    }

    /// Follows a path of child names, e.g. `["link", "collision", "geometry"]`.
    pub fn path(&self, names: &[&str]) -> Option<&Element> {
        names.iter().try_fold(self, |e, n| e.child(n))
    }
}

/// A syntax problem, with the line where it was found.
#[derive(Debug, Clone, PartialEq)]
pub struct SdfError {
    /// 1-based line.
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for SdfError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "line {}: {}", self.line, self.message)
    }
}

impl std::error::Error for SdfError {}

/// Parses a document and returns its root element.
pub fn parse(text: &str) -> Result<Element, SdfError> {
    let bytes = text.as_bytes();
    let mut i = 0;
    let mut line = 1;
    // Stack of open elements; index 0 is a synthetic document node.
    let mut stack: Vec<Element> = vec![Element {
        name: String::new(),
        attrs: vec![],
        children: vec![],
        text: String::new(),
        line: 1,
    }];
    let err = |line: usize, message: String| SdfError { line, message };

    while i < bytes.len() {
        if bytes[i] != b'<' {
            let start = i;
            while i < bytes.len() && bytes[i] != b'<' {
                if bytes[i] == b'\n' {
                    line += 1;
                }
                i += 1;
            }
            let t = text[start..i].trim();
            if !t.is_empty() {
                let top = stack.last_mut().expect("document node");
                if !top.text.is_empty() {
                    top.text.push(' ');
                }
                top.text.push_str(t);
            }
            continue;
        }
        let tag_line = line;
        // Comments, processing instructions and declarations are skipped whole.
        let mut skipped = false;
        for (open, close) in [
            ("<!--", "-->"),
            ("<?", "?>"),
            ("<![CDATA[", "]]>"),
            ("<!", ">"),
        ] {
            if text[i..].starts_with(open) {
                let Some(end) = text[i..].find(close) else {
                    return Err(err(
                        tag_line,
                        format!("unterminated `{open}` (file truncated?)"),
                    ));
                };
                line += text[i..i + end].matches('\n').count();
                i += end + close.len();
                skipped = true;
                break;
            }
        }
        if skipped {
            continue;
        }
        // A tag: find its end, skipping over quoted attribute values.
        let mut j = i + 1;
        let mut quote: Option<u8> = None;
        while j < bytes.len() {
            let c = bytes[j];
            match quote {
                Some(q) if c == q => quote = None,
                Some(_) => {}
                None if c == b'"' || c == b'\'' => quote = Some(c),
                None if c == b'>' => break,
                None if c == b'<' => {
                    return Err(err(
                        tag_line,
                        "a tag is not closed before the next `<`".into(),
                    ));
                }
                None => {}
            }
            j += 1;
        }
        if j >= bytes.len() {
            return Err(err(
                tag_line,
                "a tag is cut off at the end of the file (file truncated?)".into(),
            ));
        }
        let inner = &text[i + 1..j];
        line += inner.matches('\n').count();
        i = j + 1;

        if let Some(name) = inner.strip_prefix('/') {
            let name = name.trim();
            let top = stack.pop().expect("document node");
            if stack.is_empty() || top.name != name {
                return Err(err(
                    tag_line,
                    if stack.is_empty() {
                        format!("closing tag </{name}> without an open element")
                    } else {
                        format!(
                            "closing tag </{name}> does not match <{}> opened on line {}",
                            top.name, top.line
                        )
                    },
                ));
            }
            stack.last_mut().expect("parent").children.push(top);
            continue;
        }
        let self_closing = inner.ends_with('/');
        let inner = inner.trim_end_matches('/');
        let (name, attrs) = parse_tag(inner).map_err(|m| err(tag_line, m))?;
        let el = Element {
            name,
            attrs,
            children: vec![],
            text: String::new(),
            line: tag_line,
        };
        if self_closing {
            stack.last_mut().expect("parent").children.push(el);
        } else {
            // Gazebo worlds nest a dozen deep; a bound keeps the tree (and the recursion
            // that searches and drops it) off the end of the stack.
            if stack.len() > MAX_DEPTH {
                return Err(err(
                    tag_line,
                    format!("elements nested deeper than {MAX_DEPTH} (not a world file?)"),
                ));
            }
            stack.push(el);
        }
    }
    if stack.len() > 1 {
        let open = stack.last().expect("open element");
        return Err(err(
            line,
            format!(
                "file ends inside <{}> opened on line {} (file truncated?)",
                open.name, open.line
            ),
        ));
    }
    let mut doc = stack.pop().expect("document node");
    match doc.children.len() {
        0 => Err(err(line, "no elements in the file".into())),
        1 => Ok(doc.children.pop().expect("one root")),
        _ => Err(err(
            doc.children[1].line,
            "more than one root element".into(),
        )),
    }
}

/// Splits the inside of a start tag into its name and attributes, accepting `key=` with no
/// value (as Gazebo does for `frame=`).
fn parse_tag(inner: &str) -> Result<(String, Vec<(String, String)>), String> {
    let s = inner.trim();
    let name_end = s.find(|c: char| c.is_whitespace()).unwrap_or(s.len());
    let name = &s[..name_end];
    if name.is_empty()
        || !name
            .chars()
            .all(|c| c.is_alphanumeric() || "_-:.".contains(c))
    {
        return Err(format!("malformed tag `<{inner}>`"));
    }
    let mut attrs = Vec::new();
    let rest = &s.as_bytes()[name_end..];
    let mut k = 0;
    let text = &s[name_end..];
    while k < rest.len() {
        while k < rest.len() && rest[k].is_ascii_whitespace() {
            k += 1;
        }
        if k >= rest.len() {
            break;
        }
        let key_start = k;
        while k < rest.len() && rest[k] != b'=' && !rest[k].is_ascii_whitespace() {
            k += 1;
        }
        let key = text[key_start..k].to_string();
        while k < rest.len() && rest[k].is_ascii_whitespace() {
            k += 1;
        }
        let mut value = String::new();
        if k < rest.len() && rest[k] == b'=' {
            k += 1;
            while k < rest.len() && rest[k].is_ascii_whitespace() {
                k += 1;
            }
            if k < rest.len() && (rest[k] == b'"' || rest[k] == b'\'') {
                let q = rest[k];
                let v_start = k + 1;
                k += 1;
                while k < rest.len() && rest[k] != q {
                    k += 1;
                }
                if k >= rest.len() {
                    return Err(format!("unterminated attribute value in `<{inner}>`"));
                }
                value = text[v_start..k].to_string();
                k += 1;
            } else {
                // Unquoted (or empty, as in `frame=`): up to the next whitespace.
                let v_start = k;
                while k < rest.len() && !rest[k].is_ascii_whitespace() {
                    k += 1;
                }
                value = text[v_start..k].to_string();
            }
        }
        if key.is_empty() {
            return Err(format!("malformed attribute in `<{inner}>`"));
        }
        attrs.push((key, value));
    }
    Ok((name.to_string(), attrs))
}

/// How deep elements may nest.
pub const MAX_DEPTH: usize = 100;

/// The largest magnitude of a number in a world file (m): a world this simulator can hold
/// spans far less (see the global planner's cell limit).
pub const MAX_COORDINATE: f64 = 1e4;

/// Parses whitespace-separated numbers (a `<pose>` or `<size>`), requiring exactly `n`, each
/// finite and within ±[`MAX_COORDINATE`].
pub fn numbers(e: &Element, n: usize) -> Result<Vec<f64>, SdfError> {
    let vals: Result<Vec<f64>, _> = e.text.split_whitespace().map(str::parse::<f64>).collect();
    match vals {
        Ok(v) if v.len() == n && v.iter().all(|x| x.abs() <= MAX_COORDINATE) => Ok(v),
        Ok(v) if v.len() != n => Err(SdfError {
            line: e.line,
            message: format!(
                "<{}> should hold {n} numbers, found {} (`{}`)",
                e.name,
                v.len(),
                e.text
            ),
        }),
        Ok(v) if v.iter().all(|x| x.is_finite()) => Err(SdfError {
            line: e.line,
            message: format!(
                "<{}> holds a value beyond ±{MAX_COORDINATE} m: `{}`",
                e.name, e.text
            ),
        }),
        _ => Err(SdfError {
            line: e.line,
            message: format!(
                "<{}> holds a value that is not a finite number: `{}`",
                e.name, e.text
            ),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accepts_gazebo_quirks() {
        let doc = "<?xml version=\"1.0\" ?>\n<sdf version=\"1.6\"><world name=\"default\">\n\
                   <model name=\"w\"><static>1</static>\\   <pose frame=>-10 0 .5 0 0 0</pose></model>\n\
                   <!-- a comment --><!-- another --><plugin name='p' filename='p.so'/></world></sdf>";
        let root = parse(doc).unwrap();
        assert_eq!(root.name, "sdf");
        let world = root.child("world").unwrap();
        let model = world.child("model").unwrap();
        let pose = model.child("pose").unwrap();
        assert_eq!(pose.attr("frame"), Some(""));
        assert_eq!(
            numbers(pose, 6).unwrap(),
            vec![-10.0, 0.0, 0.5, 0.0, 0.0, 0.0]
        );
        assert_eq!(
            world.child("plugin").unwrap().attr("filename"),
            Some("p.so")
        );
    }

    #[test]
    fn truncation_is_an_error() {
        let e = parse("<sdf>\n<world>\n<model name='a'>\n").unwrap_err();
        assert!(e.message.contains("file ends inside <model>"), "{e}");
        let e = parse("<sdf><world><model name='a").unwrap_err();
        assert!(e.message.contains("cut off"), "{e}");
    }

    #[test]
    fn mismatched_tags_are_an_error() {
        let e = parse("<sdf>\n<world></model></sdf>").unwrap_err();
        assert_eq!(e.line, 2);
        assert!(e.message.contains("does not match <world>"));
    }
}
