//! Configuration files that never guess: the one completeness rule and the
//! one error wording for every omm TOML file read as a structure (the
//! scenario, `omm-controller`'s configuration).
//!
//! * A file must write every field of the structure, or say `defaults =
//!   true` (a top-level key) to take the documented default of every field
//!   it leaves out. A missing field is an error naming the file, the field
//!   and its expected form (with the default as the example).
//! * Which fields exist is not listed by hand: [`first_missing`] walks the
//!   structure's own serialised form (a complete value of it, e.g. the
//!   defaults), so a field added to the Rust structure is required at once.
//! * [`humanize`] rewrites serde's wording so that no error names a Rust
//!   type (`f64`, `usize`, `struct Foo`, …).
//!
//! Not real-time safe: used at load time.

/// The top-level key that lets a file leave fields out.
pub const DEFAULTS_KEY: &str = "defaults";

/// A field the file does not write.
#[derive(Debug, Clone, PartialEq)]
pub struct Missing {
    /// Dotted path (`controller.rbf`, `period_s`).
    pub path: String,
    /// What it must be, with the default as the example.
    pub expected: String,
    /// The other missing fields (dotted paths), for the message.
    pub others: Vec<String>,
    /// The field has no default: `defaults = true` does not help.
    pub no_default: bool,
}

impl std::fmt::Display for Missing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "is missing: expected {}", self.expected)?;
        if !self.others.is_empty() {
            let shown: Vec<&str> = self.others.iter().take(8).map(String::as_str).collect();
            write!(
                f,
                "; also missing: {}{}",
                shown.join(", "),
                if self.others.len() > shown.len() {
                    format!(" and {} more", self.others.len() - shown.len())
                } else {
                    String::new()
                }
            )?;
        }
        if self.no_default {
            return Ok(());
        }
        write!(
            f,
            " (write every field, or put `{DEFAULTS_KEY} = true` at the top of the file \
             to take the documented default of each field left out)"
        )
    }
}

/// The kind of a TOML value in words, with `v` as the example.
fn form(path: &str, v: &toml::Value) -> String {
    let key = path.rsplit('.').next().unwrap_or(path);
    match v {
        toml::Value::Table(t) => {
            let keys: Vec<&str> = t.keys().map(String::as_str).collect();
            format!("a table [{path}] with {}", keys.join(", "))
        }
        toml::Value::Array(a) => format!(
            "an array of {} values, e.g. `{key} = {}`",
            a.len(),
            toml_inline(v)
        ),
        toml::Value::String(_) => format!("a string, e.g. `{key} = {}`", toml_inline(v)),
        toml::Value::Integer(_) => format!("a whole number, e.g. `{key} = {}`", toml_inline(v)),
        toml::Value::Float(_) => format!("a number, e.g. `{key} = {}`", toml_inline(v)),
        toml::Value::Boolean(_) => format!("true or false, e.g. `{key} = {}`", toml_inline(v)),
        toml::Value::Datetime(_) => format!("a date, e.g. `{key} = {}`", toml_inline(v)),
    }
}

fn toml_inline(v: &toml::Value) -> String {
    match v {
        toml::Value::Float(x) if x.fract() == 0.0 && x.abs() < 1e15 => format!("{x:.1}"),
        other => other.to_string(),
    }
}

/// The first field of `reference` (a complete value of the structure,
/// serialised) that `user` does not write, with the others. Descends into
/// tables present on both sides; a value whose kind differs (a preset name
/// where the reference has a table, a scalar gain where it has a matrix) is
/// left to the structure's own parser. `exempt` lists dotted paths that may
/// be absent.
pub fn first_missing(
    user: &toml::Table,
    reference: &toml::Table,
    exempt: &[&str],
) -> Option<Missing> {
    let mut all = Vec::new();
    walk(user, reference, "", exempt, &mut all);
    let mut it = all.into_iter();
    let (path, expected) = it.next()?;
    Some(Missing {
        path,
        expected,
        others: it.map(|(p, _)| p).collect(),
        no_default: false,
    })
}

fn walk(
    user: &toml::Table,
    reference: &toml::Table,
    prefix: &str,
    exempt: &[&str],
    out: &mut Vec<(String, String)>,
) {
    for (k, rv) in reference {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        if exempt.contains(&path.as_str()) {
            continue;
        }
        match (user.get(k), rv) {
            (None, _) => out.push((path.clone(), form(&path, rv))),
            (Some(toml::Value::Table(u)), toml::Value::Table(r)) => {
                walk(u, r, &path, exempt, out);
            }
            _ => {}
        }
    }
}

/// serde's "missing field `X`" for a field without a default, turned into
/// the [`Missing`] of its dotted path (the first path of `reference`
/// absent from `user` whose last part is `X`); `None` for other errors.
pub fn missing_without_default(
    serde_msg: &str,
    user: &toml::Table,
    reference: Option<&toml::Table>,
) -> Option<Missing> {
    let rest = serde_msg.split("missing field `").nth(1)?;
    let name = rest.split('`').next()?;
    let mut all = Vec::new();
    walk(user, reference?, "", &[], &mut all);
    let (path, expected) = all
        .into_iter()
        .find(|(p, _)| p == name || p.ends_with(&format!(".{name}")))?;
    Some(Missing {
        path,
        expected: format!("{expected} (this field has no default)"),
        others: Vec::new(),
        no_default: true,
    })
}

/// Reads and removes the `defaults` key of `table`: `Ok(true)` when the
/// file says `defaults = true`.
pub fn take_defaults(table: &mut toml::Table) -> Result<bool, String> {
    match table.remove(DEFAULTS_KEY) {
        None => Ok(false),
        Some(toml::Value::Boolean(b)) => Ok(b),
        Some(v) => Err(format!(
            "{DEFAULTS_KEY} = {v} must be true (take the documented default of each field \
             left out) or false"
        )),
    }
}

/// `text` with its top-level `defaults = …` line turned into a comment, so
/// the structure's parser (which refuses unknown keys) sees the rest with
/// the same line numbers.
pub fn without_defaults_line(text: &str) -> String {
    let mut out = String::with_capacity(text.len() + 2);
    let mut top = true;
    for line in text.split_inclusive('\n') {
        let t = line.trim_start();
        if t.starts_with('[') {
            top = false;
        }
        let is_key = top
            && t.strip_prefix(DEFAULTS_KEY)
                .is_some_and(|r| r.trim_start().starts_with('='));
        if is_key {
            out.push('#');
        }
        out.push_str(line);
    }
    out
}

/// serde's message without Rust type names: `f64` → "a number", `usize`
/// → "a whole number", `struct Foo` → "a table", `a sequence` → "an
/// array", `enum Foo` → "one of the listed values"; newlines folded.
pub fn humanize(msg: &str) -> String {
    let mut s = msg.trim().replace('\n', " ");
    for (from, to) in [
        ("a sequence", "an array"),
        ("a map", "a table"),
        ("expected f64", "expected a number"),
        ("expected f32", "expected a number"),
        ("expected a borrowed string", "expected a string"),
    ] {
        s = s.replace(from, to);
    }
    for int in [
        "usize", "u64", "u32", "u16", "u8", "isize", "i64", "i32", "i16", "i8",
    ] {
        s = s.replace(&format!("expected {int}"), "expected a whole number");
    }
    for kind in ["struct ", "enum ", "untagged enum "] {
        while let Some(i) = s.find(&format!("expected {kind}")) {
            let start = i + "expected ".len();
            let name_start = start + kind.len();
            let end = s[name_start..]
                .find(|c: char| !(c.is_alphanumeric() || c == '_'))
                .map_or(s.len(), |j| name_start + j);
            let word = if kind == "struct " {
                "a table"
            } else {
                "one of the listed values"
            };
            s.replace_range(start..end, word);
        }
    }
    // Spaces of toml's span drawing, folded into one line.
    let mut out = String::with_capacity(s.len());
    let mut prev_space = false;
    for c in s.chars() {
        if c == ' ' {
            if !prev_space {
                out.push(c);
            }
            prev_space = true;
        } else {
            out.push(c);
            prev_space = false;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(s: &str) -> toml::Table {
        s.parse().unwrap()
    }

    #[test]
    fn missing_fields_are_found_in_nested_tables_and_named_with_their_form() {
        let r = table("name = \"x\"\nperiod_s = 0.001\n[c]\nkp = 5.0\n[c.rbf]\nnodes = 7\n");
        let u = table("name = \"y\"\n[c]\nkp = [1.0, 2.0, 3.0]\n");
        let m = first_missing(&u, &r, &[]).unwrap();
        // Keys in the table's order (alphabetical): c.rbf, then period_s.
        assert_eq!(m.path, "c.rbf");
        assert!(m.expected.starts_with("a table [c.rbf] with nodes"), "{m}");
        assert_eq!(m.others, vec!["period_s".to_string()]);
        let only = first_missing(&u, &r, &["c.rbf"]).unwrap();
        assert!(
            only.expected.contains("a number, e.g. `period_s = 0.001`"),
            "{only}"
        );
        assert!(m.to_string().contains("defaults = true"), "{m}");
        assert!(first_missing(&u, &r, &["period_s", "c.rbf"]).is_none());
        let u = table("period_s = 1.0\n[c]\nkp = 1.0\n[c.rbf]\nnodes = 3\n");
        assert_eq!(first_missing(&u, &r, &[]).unwrap().path, "name");
    }

    #[test]
    fn the_defaults_key_is_read_and_its_line_commented_out() {
        let mut t = table("defaults = true\nname = \"x\"\n");
        assert_eq!(take_defaults(&mut t), Ok(true));
        assert!(!t.contains_key("defaults"));
        let mut t = table("defaults = \"yes\"\n");
        assert!(take_defaults(&mut t).unwrap_err().contains("must be true"));
        let s = without_defaults_line("# c\ndefaults = true\nname = 1\n[t]\ndefaults = 2\n");
        assert_eq!(s, "# c\n#defaults = true\nname = 1\n[t]\ndefaults = 2\n");
    }

    #[test]
    fn serde_wording_names_no_rust_type() {
        let h = humanize("invalid type: string \"x\", expected f64");
        assert_eq!(h, "invalid type: string \"x\", expected a number");
        let h = humanize("invalid type: integer `3`, expected struct Sinusoid");
        assert_eq!(h, "invalid type: integer `3`, expected a table");
        let h = humanize("invalid type: map, expected usize\n  |\n");
        assert!(h.contains("expected a whole number"), "{h}");
        assert!(humanize("expected a sequence").contains("an array"));
    }
}
