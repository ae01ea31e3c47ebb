//! Named holes in WGSL templates. A hole is a whole line ending in `// @NAME` (NAME made of
//! lowercase letters, digits and `_`): the template stays valid WGSL as written (the hole's
//! line holds a default, or is only a comment), and [`fill`] replaces every hole's line
//! with the text given for its name. Every hole must be filled exactly once and every name
//! given must be a hole, so a renamed hole fails at the first build (and in
//! tests/shader_validation.rs), never silently.

/// The hole name of a template line, if the line is a hole.
fn hole_name(line: &str) -> Option<&str> {
    let (_, tail) = line.rsplit_once("// @")?;
    let name = tail.trim_end();
    let ok = !name.is_empty()
        && name
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_');
    ok.then_some(name)
}

/// The hole names of `template`, in order.
pub fn holes(template: &str) -> Vec<&str> {
    template.lines().filter_map(hole_name).collect()
}

/// `template` with the line of every hole replaced by its text (`fills`: (name, text); a
/// text without a trailing newline gets one). Panics, naming the template and the hole,
/// when a hole is left unfilled, filled twice, or a name is not a hole of the template:
/// templates are compiled into the binary, so this is a programming error caught by the
/// shader tests.
pub fn fill(what: &str, template: &str, fills: &[(&str, &str)]) -> String {
    let names = holes(template);
    for (i, (n, _)) in fills.iter().enumerate() {
        assert!(
            names.contains(n),
            "{what}: `{n}` is not a hole of the template (holes: {names:?})"
        );
        assert!(
            !fills[..i].iter().any(|(m, _)| m == n),
            "{what}: hole `{n}` is given twice"
        );
    }
    let mut out = String::with_capacity(template.len() * 2);
    for line in template.lines() {
        match hole_name(line) {
            Some(n) => {
                let text = fills
                    .iter()
                    .find(|(m, _)| *m == n)
                    .unwrap_or_else(|| panic!("{what}: hole `{n}` is not filled"))
                    .1;
                out.push_str(text);
                if !text.is_empty() && !text.ends_with('\n') {
                    out.push('\n');
                }
            }
            None => {
                out.push_str(line);
                out.push('\n');
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fills_every_hole_by_name() {
        let t = "a\nconst K: u32 = 3u; // @k\n    // @body\nz\n";
        assert_eq!(holes(t), ["k", "body"]);
        let s = fill(
            "t",
            t,
            &[("body", "    x;\n    y;"), ("k", "const K: u32 = 5u;")],
        );
        assert_eq!(s, "a\nconst K: u32 = 5u;\n    x;\n    y;\nz\n");
    }

    #[test]
    #[should_panic(expected = "hole `body` is not filled")]
    fn an_unfilled_hole_panics() {
        fill("t", "// @k\n// @body\n", &[("k", "")]);
    }

    #[test]
    #[should_panic(expected = "`nope` is not a hole")]
    fn an_unknown_name_panics() {
        fill("t", "// @k\n", &[("k", ""), ("nope", "")]);
    }

    #[test]
    fn comments_that_are_not_holes_stay() {
        let t = "// see @Body here\n// e-mail a@b.c\n";
        assert!(holes(t).is_empty());
        assert_eq!(fill("t", t, &[]), t);
    }
}
