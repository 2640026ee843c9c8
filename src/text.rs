//! Text shared by messages and tables: numbers in a compact form, and input quoted with its
//! control characters escaped, so that one error line stays one short, printable line.

/// `x` in at most about a dozen characters: Rust's shortest round-trip form where that is short
/// (0, and magnitudes in [1e-4, 1e6)), else scientific (`1e300`, `1.5e-320`, `-2.5e7`);
/// `NaN`, `inf` and `-inf` as Rust writes them.
pub fn compact(x: f64) -> String {
    let a = x.abs();
    if !x.is_finite() || a == 0.0 || (1e-4..1e6).contains(&a) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// A point or box corner as `(x, y, z)`, each coordinate in the f32's own shortest round-trip
/// form (`0.1`, not `0.10000000149011612`; scientific outside [1e-4, 1e6); `NaN`, `inf`), for
/// messages that quote geometry (not Rust's `Vec3(…)` debug form).
pub fn point(v: [f32; 3]) -> String {
    let c = |x: f32| {
        let a = x.abs();
        if !x.is_finite() || a == 0.0 || (1e-4..1e6).contains(&a) {
            format!("{x}")
        } else {
            format!("{x:e}")
        }
    };
    format!("({}, {}, {})", c(v[0]), c(v[1]), c(v[2]))
}

/// `s` with every control character (C0, DEL, C1) written as an escape (`\0`, `\t`, `\r`, `\n`,
/// else `\x1b` or `\u{85}`), so quoted input cannot break or garble the line it is quoted in.
pub fn escape_control(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '\0' => out.push_str("\\0"),
            '\t' => out.push_str("\\t"),
            '\r' => out.push_str("\\r"),
            '\n' => out.push_str("\\n"),
            c if (c as u32) < 0x80 && c.is_control() => {
                out.push_str(&format!("\\x{:02x}", c as u32))
            }
            c if c.is_control() => out.push_str(&format!("\\u{{{:x}}}", c as u32)),
            c => out.push(c),
        }
    }
    out
}

/// `x` with `decimals` decimals, or "–" where it is undefined (NaN or infinite: a figure of a
/// distribution that traced no ray, the build time of a tree read from a file), for tables.
pub fn fixed_or_dash(x: f64, decimals: usize) -> String {
    if x.is_finite() {
        format!("{x:.decimals$}")
    } else {
        "–".to_string()
    }
}

/// One CSV field (RFC 4180): as it is, unless it holds a comma, a double quote, CR or LF; then in
/// double quotes, each double quote doubled (`a,b` → `"a,b"`, `say "hi"` → `"say ""hi"""`).
pub fn csv_field(s: &str) -> std::borrow::Cow<'_, str> {
    if s.contains([',', '"', '\r', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\"")).into()
    } else {
        s.into()
    }
}

/// Text for a Markdown table cell or line: the characters that would end a cell or start inline
/// markup (backslash, `|`, backtick, `*`, `<`, `>`) backslash-escaped, as CommonMark allows for
/// any ASCII punctuation, and line breaks as spaces, so that `p|q<i>` stays one cell that reads
/// `p|q<i>`. [`crate::report::html::markdown_to_html`] reads the escapes back.
pub fn md_cell(s: &str) -> std::borrow::Cow<'_, str> {
    const SPECIAL: [char; 8] = ['\\', '|', '`', '*', '<', '>', '\r', '\n'];
    if !s.contains(SPECIAL) {
        return s.into();
    }
    let mut out = String::with_capacity(s.len() + 8);
    for c in s.chars() {
        match c {
            '\r' | '\n' => out.push(' '),
            c if SPECIAL.contains(&c) => {
                out.push('\\');
                out.push(c);
            }
            c => out.push(c),
        }
    }
    out.into()
}

#[cfg(test)]
mod tests {
    #[test]
    fn points_are_short_and_exact() {
        assert_eq!(super::point([0.0, 2.5, -3.0]), "(0, 2.5, -3)");
        assert_eq!(super::point([0.1, 1e-7, 3e9]), "(0.1, 1e-7, 3e9)");
        assert_eq!(
            super::point([f32::NAN, f32::INFINITY, -f32::INFINITY]),
            "(NaN, inf, -inf)"
        );
        assert_eq!(super::point([-0.0, 1e6, 0.0001]), "(-0, 1e6, 0.0001)");
    }

    use super::*;

    /// Fields and cells that hold the separators are quoted or escaped; plain ones are untouched.
    #[test]
    fn csv_fields_and_markdown_cells() {
        assert_eq!(csv_field("room"), "room");
        assert_eq!(csv_field("a,b"), "\"a,b\"");
        assert_eq!(csv_field("say \"hi\""), "\"say \"\"hi\"\"\"");
        assert_eq!(csv_field("two\nlines"), "\"two\nlines\"");
        assert_eq!(md_cell("forest:20k"), "forest:20k");
        assert_eq!(md_cell("my_scene"), "my_scene");
        assert_eq!(md_cell("p|q<i>&"), "p\\|q\\<i\\>&");
        assert_eq!(md_cell("a\\|b"), "a\\\\\\|b");
        assert_eq!(md_cell("`x` **y**"), "\\`x\\` \\*\\*y\\*\\*");
        assert_eq!(md_cell("one\ntwo"), "one two");
        assert_eq!(fixed_or_dash(1.234, 2), "1.23");
        assert_eq!(fixed_or_dash(f64::NAN, 2), "–");
    }

    #[test]
    fn compact_numbers_stay_short() {
        assert_eq!(compact(1.0), "1");
        assert_eq!(compact(1.5), "1.5");
        assert_eq!(compact(0.0), "0");
        assert_eq!(compact(-0.25), "-0.25");
        assert_eq!(compact(123456.5), "123456.5");
        assert_eq!(compact(1e6), "1e6");
        assert_eq!(compact(1e300), "1e300");
        assert_eq!(compact(-2.5e7), "-2.5e7");
        assert_eq!(compact(1e-320), "1e-320");
        assert_eq!(compact(5e-5), "5e-5");
        assert_eq!(compact(f64::INFINITY), "inf");
        assert_eq!(compact(f64::NAN), "NaN");
        for x in [1e308, -1e-300, 3.0e-7, 7.25e12] {
            assert!(compact(x).len() <= 12, "{}", compact(x));
            assert_eq!(compact(x).parse::<f64>().unwrap(), x);
        }
    }

    #[test]
    fn control_characters_are_escaped() {
        assert_eq!(escape_control("0\0"), "0\\0");
        assert_eq!(escape_control("a\tb\r\n"), "a\\tb\\r\\n");
        assert_eq!(escape_control("\x1b[31m"), "\\x1b[31m");
        assert_eq!(escape_control("x\u{7f}"), "x\\x7f");
        assert_eq!(escape_control("\u{85}"), "\\u{85}");
        assert_eq!(escape_control("plain é text"), "plain é text");
    }
}
