//! File comments: the XML of the HD comment (`<HDcomment>`, a text and named properties)
//! and of the FH comment (`<FHcomment>`, the tool that wrote the file), and reading them
//! back.
//!
//! Schema (ASAM MDF 4.1, `hd_comment.xsd` / `fh_comment.xsd`): an HD comment holds `<TX>`
//! and `<common_properties>` with one `<e name="…">value</e>` per property; an FH comment
//! holds the mandatory `<TX>`, `<tool_id>`, `<tool_vendor>` and `<tool_version>`.

/// The XML namespace of MDF 4 comments.
const NAMESPACE: &str = "http://www.asam.net/mdf/v4";

/// A file comment: free text and named properties (`<common_properties>`), in order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Comment {
    /// Free text (`<TX>`), may span lines.
    pub text: String,
    /// Named properties (`<e name="…">`), in the order written.
    pub properties: Vec<(String, String)>,
}

impl Comment {
    /// The value of property `name`.
    pub fn get(&self, name: &str) -> Option<&str> {
        self.properties
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_str())
    }

    /// Sets property `name` to `value` (replacing it, or appending it when new).
    pub fn set(&mut self, name: &str, value: impl Into<String>) {
        let value = value.into();
        match self.properties.iter_mut().find(|(k, _)| k == name) {
            Some((_, v)) => *v = value,
            None => self.properties.push((name.to_string(), value)),
        }
    }

    /// The `<HDcomment>` XML of this comment.
    pub fn hd_xml(&self) -> String {
        let mut s = format!(
            "<HDcomment xmlns=\"{NAMESPACE}\">\n<TX>{}</TX>\n",
            escape(&self.text)
        );
        if !self.properties.is_empty() {
            s.push_str("<common_properties>\n");
            for (k, v) in &self.properties {
                s.push_str(&format!("<e name=\"{}\">{}</e>\n", escape(k), escape(v)));
            }
            s.push_str("</common_properties>\n");
        }
        s.push_str("</HDcomment>");
        s
    }

    /// Reads a comment from the text of a TX block (plain text) or MD block (XML): `<TX>`
    /// becomes the text and every `<e name="…">` a property.
    pub fn parse(text: &str) -> Comment {
        if !text.trim_start().starts_with('<') {
            return Comment {
                text: text.to_string(),
                properties: Vec::new(),
            };
        }
        let mut properties = Vec::new();
        let mut rest = text;
        while let Some(i) = rest.find("<e ") {
            rest = &rest[i + 3..];
            let Some(close) = rest.find('>') else { break };
            let attrs = &rest[..close];
            let name = attribute(attrs, "name").unwrap_or_default();
            if attrs.ends_with('/') {
                properties.push((unescape(&name), String::new()));
                rest = &rest[close + 1..];
                continue;
            }
            let body = &rest[close + 1..];
            let Some(end) = body.find("</e>") else { break };
            properties.push((unescape(&name), unescape(&body[..end])));
            rest = &body[end + 4..];
        }
        Comment {
            text: element_text(text, "TX").unwrap_or_default(),
            properties,
        }
    }
}

/// The tool that writes a file, for the FH block (and `id_prog` of the ID block).
#[derive(Debug, Clone, PartialEq)]
pub struct Tool {
    /// Short name (`<tool_id>`; its first 8 bytes are the ID block's `id_prog`).
    pub id: String,
    /// Who makes it (`<tool_vendor>`).
    pub vendor: String,
    /// Its version (`<tool_version>`).
    pub version: String,
    /// What it did (`<TX>` of the FH comment), e.g. "recorded by hil run".
    pub action: String,
}

impl Tool {
    /// The `<FHcomment>` XML.
    pub fn fh_xml(&self) -> String {
        format!(
            "<FHcomment xmlns=\"{NAMESPACE}\">\n<TX>{}</TX>\n<tool_id>{}</tool_id>\n<tool_vendor>{}</tool_vendor>\n<tool_version>{}</tool_version>\n</FHcomment>",
            escape(&self.action),
            escape(&self.id),
            escape(&self.vendor),
            escape(&self.version)
        )
    }
}

/// The text of the first `<tag>…</tag>` (or `<tag/>`: empty) in `xml`, unescaped.
pub fn element_text(xml: &str, tag: &str) -> Option<String> {
    let open = format!("<{tag}>");
    if let Some(i) = xml.find(&open) {
        let body = &xml[i + open.len()..];
        let end = body.find(&format!("</{tag}>"))?;
        return Some(unescape(&body[..end]));
    }
    xml.contains(&format!("<{tag}/>")).then(String::new)
}

/// The text a TX or MD block gives for a name, unit or comment: a TX block's text as is, an
/// MD block's `<TX>` element (or the XML itself when it has none).
pub fn plain(text: &str) -> String {
    if text.trim_start().starts_with('<') {
        element_text(text, "TX").unwrap_or_else(|| text.to_string())
    } else {
        text.to_string()
    }
}

fn attribute(attrs: &str, name: &str) -> Option<String> {
    for quote in ['"', '\''] {
        let key = format!("{name}={quote}");
        if let Some(i) = attrs.find(&key) {
            let v = &attrs[i + key.len()..];
            return v.find(quote).map(|end| v[..end].to_string());
        }
    }
    None
}

/// `s` with the XML special characters escaped; control characters that XML 1.0 cannot
/// hold become U+FFFD.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            '\n' | '\t' | '\r' => out.push(c),
            c if (c as u32) < 0x20 => out.push('\u{FFFD}'),
            c => out.push(c),
        }
    }
    out
}

/// `s` with the five XML entities and numeric character references resolved.
pub fn unescape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut rest = s;
    while let Some(i) = rest.find('&') {
        out.push_str(&rest[..i]);
        rest = &rest[i..];
        let Some(end) = rest.find(';') else { break };
        let entity = &rest[1..end];
        let c = match entity {
            "amp" => Some('&'),
            "lt" => Some('<'),
            "gt" => Some('>'),
            "quot" => Some('"'),
            "apos" => Some('\''),
            e if e.starts_with("#x") => u32::from_str_radix(&e[2..], 16)
                .ok()
                .and_then(char::from_u32),
            e if e.starts_with('#') => e[1..].parse().ok().and_then(char::from_u32),
            _ => None,
        };
        match c {
            Some(c) => {
                out.push(c);
                rest = &rest[end + 1..];
            }
            None => {
                out.push('&');
                rest = &rest[1..];
            }
        }
    }
    out.push_str(rest);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hd_comment_reads_back() {
        let mut c = Comment {
            text: "graph <a> & \"b\"\nsecond line".into(),
            properties: vec![("graph".into(), "x/y.ron".into())],
        };
        c.set("rows", "12");
        c.set("graph", "z & <w>.ron");
        let back = Comment::parse(&c.hd_xml());
        assert_eq!(back, c);
        assert_eq!(back.get("rows"), Some("12"));
        assert_eq!(back.get("missing"), None);
    }

    #[test]
    fn plain_text_and_references() {
        assert_eq!(Comment::parse("just text").text, "just text");
        assert_eq!(plain("<CNunit><TX>N&#183;m</TX></CNunit>"), "N·m");
        assert_eq!(plain("rad/s"), "rad/s");
        assert_eq!(unescape("a &unknown; b &#x41;"), "a &unknown; b A");
        assert_eq!(
            element_text("<HDcomment><TX/></HDcomment>", "TX").unwrap(),
            ""
        );
    }
}
