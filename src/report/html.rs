//! One self-contained HTML page (`siroh report`, `siroh bench --html`): inline CSS, inline SVG
//! charts, PNG images as `data:` URIs, and a small inline script; nothing is fetched.
//!
//! The script is the page's own check: on load it counts the tables and rows and writes
//! `<p id="report-status">report ok: T tables, R rows</p>`; any script error (`window.onerror`)
//! writes `report error: ...` there instead. `tests/cli_report.rs` loads the page in headless
//! Chromium and reads that line from the DOM.

use base64::Engine;

/// Escape text for HTML content and attribute values.
pub fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            _ => o.push(c),
        }
    }
    o
}

/// Inline Markdown of one line: `code` and **bold**, backslash escapes of ASCII punctuation
/// (`\|`, `\*`, `` \` ``, `\<`: [`crate::text::md_cell`]) as the literal character, the rest
/// escaped.
fn inline(s: &str) -> String {
    let mut out = String::new();
    let mut chars = s.chars().peekable();
    let mut bold = false;
    let mut buf = [0u8; 4];
    while let Some(c) = chars.next() {
        match c {
            '\\' if chars.peek().is_some_and(|n| n.is_ascii_punctuation()) => {
                let n = chars.next().unwrap_or('\\');
                out += &escape(n.encode_utf8(&mut buf));
            }
            '`' => {
                // A code span runs to the next backtick (no escapes inside, as in CommonMark).
                let code: String = chars.by_ref().take_while(|&x| x != '`').collect();
                out += &format!("<code>{}</code>", escape(&code));
            }
            '*' if chars.peek() == Some(&'*') => {
                chars.next();
                out += if bold { "</b>" } else { "<b>" };
                bold = !bold;
            }
            c => out += &escape(c.encode_utf8(&mut buf)),
        }
    }
    if bold {
        out += "</b>";
    }
    out
}

/// The cells of a pipe-table row, split at every `|` that no backslash escapes (the escapes are
/// left for [`inline`]), the empty text before the leading and after the trailing pipe dropped.
fn table_cells(row: &str) -> Vec<&str> {
    let mut cells = Vec::new();
    let (mut start, mut escaped) = (0, false);
    for (i, c) in row.char_indices() {
        match c {
            _ if escaped => escaped = false,
            '\\' => escaped = true,
            '|' => {
                cells.push(row[start..i].trim());
                start = i + 1;
            }
            _ => {}
        }
    }
    cells.push(row[start..].trim());
    if cells.first() == Some(&"") {
        cells.remove(0);
    }
    if cells.len() > 1 && cells.last() == Some(&"") {
        cells.pop();
    }
    cells
}

/// The Markdown siroh writes (headings, paragraphs, pipe tables) as HTML.
pub fn markdown_to_html(md: &str) -> String {
    let mut out = String::new();
    let lines: Vec<&str> = md.lines().collect();
    let mut i = 0;
    while i < lines.len() {
        let l = lines[i].trim();
        if l.starts_with('|') {
            let mut rows = Vec::new();
            while i < lines.len() && lines[i].trim().starts_with('|') {
                rows.push(lines[i].trim());
                i += 1;
            }
            out += "<table>\n";
            for (k, r) in rows.iter().enumerate() {
                let cells = table_cells(r);
                if cells
                    .iter()
                    .all(|c| !c.is_empty() && c.chars().all(|x| "-: ".contains(x)))
                {
                    continue; // the separator row
                }
                let tag = if k == 0 { "th" } else { "td" };
                out += "<tr>";
                for c in cells {
                    out += &format!("<{tag}>{}</{tag}>", inline(c));
                }
                out += "</tr>\n";
            }
            out += "</table>\n";
            continue;
        }
        if let Some(h) = l.strip_prefix('#') {
            let level = 1 + h.chars().take_while(|&c| c == '#').count();
            let level = (level + 1).min(6);
            out += &format!(
                "<h{level}>{}</h{level}>\n",
                inline(h.trim_start_matches('#').trim())
            );
        } else if !l.is_empty() {
            out += &format!("<p>{}</p>\n", inline(l));
        }
        i += 1;
    }
    out
}

fn cell(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::String(s) => escape(s),
        serde_json::Value::Number(n) => match n.as_f64() {
            Some(x) if n.is_f64() => format!("{x:.4}"),
            _ => n.to_string(),
        },
        serde_json::Value::Null => String::new(),
        other => {
            let s = other.to_string();
            if s.len() > 80 {
                format!("{}…", escape(&s[..s.floor_char_boundary_compat(80)]))
            } else {
                escape(&s)
            }
        }
    }
}

trait FloorBoundary {
    fn floor_char_boundary_compat(&self, at: usize) -> usize;
}
impl FloorBoundary for str {
    fn floor_char_boundary_compat(&self, mut at: usize) -> usize {
        while !self.is_char_boundary(at) {
            at -= 1;
        }
        at
    }
}

/// Every array of objects in a JSON document, as one table each, headed by its path. Columns:
/// every key of any row whose value is a scalar; an object of scalars becomes one column per
/// field (`key.field`), an array of `[name, scalar]` pairs one column per name (`key.name`, as
/// the accuracy JSON's `extra`). An array of objects inside a row is a table of its own after
/// the row's table, headed `path[ROW].key` (ROW: the row's `scene`, `name`, `label`, `distribution`, `rays` or `metric`, else its
/// index): the accuracy JSON's per-scene correlations and trees; arrays deeper down are gathered
/// into one table per key (`path[].key`, first column `of` naming the row each came from), so
/// that every level reaches the page. Used for the JSON of `siroh
/// accuracy` and `siroh compare`, whose own structure the page does not need to know.
pub fn json_tables(v: &serde_json::Value) -> String {
    let mut out = String::new();
    walk(v, "", 0, &mut out);
    out
}

/// `[[name, scalar], …]` with string names.
fn named_pairs(v: &serde_json::Value) -> Option<Vec<(&str, &serde_json::Value)>> {
    let a = v.as_array()?;
    if a.is_empty() {
        return None;
    }
    a.iter()
        .map(|p| match p.as_array().map(Vec::as_slice) {
            Some([serde_json::Value::String(n), x]) if !x.is_array() && !x.is_object() => {
                Some((n.as_str(), x))
            }
            _ => None,
        })
        .collect()
}

/// The table columns of one row: `(column name, value)`.
fn row_cells(
    row: &serde_json::Map<String, serde_json::Value>,
) -> Vec<(String, &serde_json::Value)> {
    let mut cells = Vec::new();
    for (k, x) in row {
        match x {
            serde_json::Value::Object(o) => {
                for (f, y) in o {
                    if !y.is_array() && !y.is_object() {
                        cells.push((format!("{k}.{f}"), y));
                    }
                }
            }
            serde_json::Value::Array(_) => {
                if let Some(pairs) = named_pairs(x) {
                    for (n, y) in pairs {
                        cells.push((format!("{k}.{n}"), y));
                    }
                }
            }
            _ => cells.push((k.clone(), x)),
        }
    }
    cells
}

/// Deepest row-nested tables written (the accuracy JSON goes three deep:
/// `visits.trees[].distributions[].metrics[]`, `predictors[].trees[].measures.ray_set[]`).
const MAX_NESTED_TABLES: usize = 6;

/// `nested`: how many row-nested tables deep `v` is: the first level gets a table per row
/// (`path[ROW].key`), deeper ones one table per key gathering every row's (`path[].key`, first
/// column `of`).
fn walk(v: &serde_json::Value, path: &str, nested: usize, out: &mut String) {
    match v {
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                walk(x, &p, nested, out);
            }
        }
        serde_json::Value::Array(a) if a.first().is_some_and(|x| x.is_object()) => {
            let rows: Vec<Vec<(String, &serde_json::Value)>> = a
                .iter()
                .map(|r| r.as_object().map(row_cells).unwrap_or_default())
                .collect();
            let mut cols: Vec<&str> = Vec::new();
            for r in &rows {
                for (c, _) in r {
                    if !cols.contains(&c.as_str()) {
                        cols.push(c);
                    }
                }
            }
            // A gathered table's owner column first (the map orders keys alphabetically).
            if let Some(i) = cols.iter().position(|c| *c == "of").filter(|_| nested > 1) {
                let of = cols.remove(i);
                cols.insert(0, of);
            }
            if !cols.is_empty() {
                *out += &format!("<h3>{}</h3>\n<table>\n<tr>", escape(path));
                for c in &cols {
                    *out += &format!("<th>{}</th>", escape(c));
                }
                *out += "</tr>\n";
                for r in &rows {
                    *out += "<tr>";
                    for c in &cols {
                        let v = r.iter().find(|(k, _)| k == c).map(|(_, v)| cell(v));
                        *out += &format!("<td>{}</td>", v.unwrap_or_default());
                    }
                    *out += "</tr>\n";
                }
                *out += "</table>\n";
            }
            fn name(row: &serde_json::Value) -> Option<&str> {
                ["scene", "name", "label", "distribution", "rays", "metric"]
                    .iter()
                    .find_map(|k| row.get(*k).and_then(|x| x.as_str()))
            }
            // Deeper down (rows of a row's table): every row's array under one key gathered into
            // one table, its first column `of` naming the row it belongs to (the rows' own `of`
            // chained), so that no level is dropped and the page does not grow a table per row.
            if nested > 0 {
                if nested >= MAX_NESTED_TABLES {
                    return;
                }
                let id = |i: usize, row: &serde_json::Value| {
                    let own = name(row).map_or_else(|| i.to_string(), str::to_string);
                    match row.get("of").and_then(|x| x.as_str()) {
                        Some(up) => format!("{up} / {own}"),
                        None => own,
                    }
                };
                // Keys holding arrays of objects, directly or one object down (`measures.ray_set`).
                let mut keys: Vec<Vec<String>> = Vec::new();
                for row in a {
                    let Some(o) = row.as_object() else { continue };
                    for (k, x) in o {
                        let mut found = |path: Vec<String>| {
                            if !keys.contains(&path) {
                                keys.push(path);
                            }
                        };
                        if x.as_array()
                            .is_some_and(|v| v.iter().any(|y| y.is_object()))
                        {
                            found(vec![k.clone()]);
                        } else if let Some(inner) = x.as_object() {
                            for (f, y) in inner {
                                if y.as_array()
                                    .is_some_and(|v| v.iter().any(|z| z.is_object()))
                                {
                                    found(vec![k.clone(), f.clone()]);
                                }
                            }
                        }
                    }
                }
                for key in keys {
                    let mut combined = Vec::new();
                    for (i, row) in a.iter().enumerate() {
                        let mut x = row;
                        for k in &key {
                            match x.get(k) {
                                Some(y) => x = y,
                                None => break,
                            }
                        }
                        let Some(children) = x.as_array() else {
                            continue;
                        };
                        for c in children {
                            let Some(co) = c.as_object() else { continue };
                            let mut m = serde_json::Map::new();
                            m.insert("of".into(), serde_json::Value::String(id(i, row)));
                            for (k, y) in co {
                                if k != "of" {
                                    m.insert(k.clone(), y.clone());
                                }
                            }
                            combined.push(serde_json::Value::Object(m));
                        }
                    }
                    let sub = serde_json::Value::Array(combined);
                    walk(
                        &sub,
                        &format!("{path}[].{}", key.join(".")),
                        nested + 1,
                        out,
                    );
                }
                return;
            }
            for (i, row) in a.iter().enumerate() {
                let Some(o) = row.as_object() else { continue };
                // The row's name, with its index where another row has the same name.
                let id = match name(row) {
                    Some(n) if a.iter().filter(|r| name(r) == Some(n)).count() == 1 => {
                        n.to_string()
                    }
                    Some(n) => format!("{n} #{i}"),
                    None => i.to_string(),
                };
                for (k, x) in o {
                    if x.is_array() || x.is_object() {
                        walk(x, &format!("{path}[{id}].{k}"), nested + 1, out);
                    }
                }
            }
        }
        _ => {}
    }
}

/// A PNG as an `<img>` with a `data:` URI.
pub fn png_img(bytes: &[u8], alt: &str) -> String {
    format!(
        "<figure><img alt=\"{0}\" src=\"data:image/png;base64,{1}\"><figcaption>{0}</figcaption></figure>\n",
        escape(alt),
        base64::engine::general_purpose::STANDARD.encode(bytes)
    )
}

/// An SVG document inline (its XML declaration dropped).
pub fn svg_inline(svg: &str, caption: &str) -> String {
    let body = match svg.find("<svg") {
        Some(i) => &svg[i..],
        None => svg,
    };
    format!(
        "<figure class=\"chart\">{body}<figcaption>{}</figcaption></figure>\n",
        escape(caption)
    )
}

const STYLE: &str = "body{font-family:system-ui,sans-serif;margin:2em;max-width:110em;color:#222}\
table{border-collapse:collapse;margin:1em 0;font-size:0.85em}\
td,th{border:1px solid #bbb;padding:2px 6px;text-align:right}th{background:#eee}\
td:first-child,th:first-child{text-align:left}code{background:#f4f4f4;padding:0 3px}\
figure{display:inline-block;margin:1em}figure svg,figure img{max-width:100%;border:1px solid #ddd}\
#report-status{color:#777;font-size:0.8em}pre{background:#f4f4f4;padding:0.5em;white-space:pre-wrap}";

const SCRIPT: &str = "window.onerror=function(m){var s=document.getElementById('report-status');\
if(s){s.textContent='report error: '+m;}};\
window.addEventListener('load',function(){var s=document.getElementById('report-status');\
if(s.textContent.indexOf('report error')===0){return;}\
var t=document.querySelectorAll('table').length,r=document.querySelectorAll('tr').length;\
s.textContent='report ok: '+t+' tables, '+r+' rows';});";

/// The whole page around `body`.
pub fn page(title: &str, body: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; img-src data:; style-src 'unsafe-inline'; script-src 'unsafe-inline'\">\
<title>{0}</title><style>{STYLE}</style><script>{SCRIPT}</script></head>\n<body>\n<h1>{0}</h1>\n\
<p id=\"report-status\">report not checked (scripts off)</p>\n{body}</body></html>\n",
        escape(title)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markdown_tables_become_html_tables() {
        let h = markdown_to_html(
            "## Title\n\nSome `x<y` **bold**.\n\n| a | b |\n|---|--:|\n| 1 | <2> |\n",
        );
        assert!(h.contains("<h3>Title</h3>"), "{h}");
        assert!(h.contains("<code>x&lt;y</code> <b>bold</b>"), "{h}");
        assert!(
            h.contains("<tr><th>a</th><th>b</th></tr>\n<tr><td>1</td><td>&lt;2&gt;</td></tr>"),
            "{h}"
        );
    }

    /// A cell written through `text::md_cell` stays one cell and reads as written.
    #[test]
    fn escaped_pipes_stay_in_their_cell() {
        let name = "p|q<i>&`*\\";
        let md = format!(
            "| scene | n |\n|---|---|\n| {} | 2 |\n",
            crate::text::md_cell(name)
        );
        let h = markdown_to_html(&md);
        assert!(
            h.contains("<tr><td>p|q&lt;i&gt;&amp;`*\\</td><td>2</td></tr>"),
            "{h}"
        );
        assert_eq!(table_cells("| a \\| b | | c |"), ["a \\| b", "", "c"]);
    }

    #[test]
    fn json_arrays_of_objects_become_tables() {
        let v: serde_json::Value = serde_json::from_str(
            r#"{"rows":[{"name":"a","x":1.5,"v":[1]},{"name":"b","x":2}],"n":3}"#,
        )
        .unwrap();
        let h = json_tables(&v);
        assert!(
            h.contains("<h3>rows</h3>") && h.contains("<th>name</th><th>x</th></tr>"),
            "{h}"
        );
        assert!(
            h.contains("<td>a</td><td>1.5000</td>") && h.contains("<td>b</td><td>2</td>"),
            "{h}"
        );
    }

    /// The accuracy JSON's shapes: `extra` as `[name, value]` pairs, a nested object, and arrays
    /// of objects inside rows (per-scene correlations) all reach the page (the correlations and
    /// the paired Δ were dropped before).
    #[test]
    fn nested_rows_pairs_and_objects_reach_the_page() {
        let v: serde_json::Value = serde_json::from_str(
            r#"{"speed_error":[{"variant":"mt","extra":[["paired_delta_mrays_pct",-3.5],["rays",8192.0]],"ci":{"lo":-4.0,"hi":-3.0}}],
                "predictors":[{"scene":"room","triangles":1200,
                  "correlations":[{"predictor":"sah","pearson":0.91,"spearman":0.88}],
                  "trees":[{"name":"t1","cost":3.0,
                    "measures":{"ray_set":[{"rays":"primary","cost":4.0,"by_depth":[{"depth":1}]}]}}]}]}"#,
        )
        .unwrap();
        let h = json_tables(&v);
        for want in [
            "<th>extra.paired_delta_mrays_pct</th>",
            "<td>-3.5000</td>",
            "<th>ci.lo</th>",
            "<h3>predictors[room].correlations</h3>",
            "<th>pearson</th>",
            "<td>0.9100</td>",
            "<h3>predictors[room].trees</h3>",
            // Two levels down: one table of every tree's ray-set rows, each naming its tree.
            "<h3>predictors[room].trees[].measures.ray_set</h3>",
            "<tr><th>of</th><th>cost</th><th>rays</th></tr>",
            "<tr><td>t1</td><td>4.0000</td><td>primary</td></tr>",
            // Three levels down, the owners chained.
            "<h3>predictors[room].trees[].measures.ray_set[].by_depth</h3>",
            "<tr><th>of</th><th>depth</th></tr>\n<tr><td>t1 / primary</td><td>1</td></tr>",
        ] {
            assert!(h.contains(want), "{want} missing: {h}");
        }
    }
}
