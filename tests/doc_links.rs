//! README.md and docs/*.md against the repository:
//! - every relative link points at a file that exists and, when it names a
//!   section, at a heading of that file (GitHub's anchors): the docs link into
//!   each other's sections by name, and a renamed heading goes stale silently
//!   otherwise;
//! - every figure of a results table matches the committed summary it names.
//!   A table's source is an HTML comment above it (invisible when rendered):
//!
//!   ```text
//!   <!-- figures: docs/reproduce/summary.json
//!   c1: closed_loop[row].mach
//!   c2: closed_loop[row].peak_reduction_db, closed_loop[row].peak_reduction_ci95_db
//!   r3c4: docs/reproduce-medium/summary.json: open_loop.st_peaks[*], open_loop.mach
//!   c5: identification.validation.estimate.fraction_coherent%
//!   -->
//!   ```
//!
//!   `cN` maps column N (from 1) of every body row, `rMcN` one cell (row M of
//!   the body, from 1; it wins over `cN`). A path is dot-separated keys with
//!   `[k]` indices, where `[row]` is the body row (from 0) and `[*]`, or an
//!   array at the end, stands for every element; a trailing `%` scales by
//!   100; a `FILE.json:` prefix after the colon reads the line's paths from
//!   another file. The numbers of a cell, in
//!   order, must be the listed values (nulls left out), each rounded to the
//!   digits the cell shows. Unmapped columns (the paper's figures, words) are
//!   not checked.

mod common;

use serde_json::Value;
use std::collections::{HashMap, HashSet};
use std::fs;
use std::path::{Path, PathBuf};

/// GitHub's heading anchor: lower case, punctuation other than `-` and `_`
/// dropped, spaces to hyphens; a repeated heading gets `-1`, `-2`, ...
fn slug(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric() || *c == ' ' || *c == '-' || *c == '_')
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

/// Lines outside fenced code blocks, with their line numbers.
fn prose_lines(text: &str) -> Vec<(usize, &str)> {
    let mut inside = false;
    let mut out = Vec::new();
    for (k, line) in text.lines().enumerate() {
        if line.trim_start().starts_with("```") {
            inside = !inside;
            continue;
        }
        if !inside {
            out.push((k + 1, line));
        }
    }
    out
}

fn anchors(text: &str) -> HashSet<String> {
    let mut seen: HashMap<String, usize> = HashMap::new();
    let mut out = HashSet::new();
    for (_, line) in prose_lines(text) {
        let t = line.trim_start();
        if !t.starts_with('#') {
            continue;
        }
        let heading = t.trim_start_matches('#');
        if !heading.starts_with(' ') {
            continue;
        }
        let base = slug(heading);
        let n = seen.entry(base.clone()).or_insert(0);
        out.insert(if *n == 0 {
            base.clone()
        } else {
            format!("{base}-{n}")
        });
        *n += 1;
    }
    out
}

/// Drops inline code spans, whose brackets are not links.
fn without_code(line: &str) -> String {
    let mut out = String::new();
    let mut code = false;
    for c in line.chars() {
        if c == '`' {
            code = !code;
        } else if !code {
            out.push(c);
        }
    }
    out
}

/// The targets of `[text](target)` on a line.
fn link_targets(line: &str) -> Vec<String> {
    let line = without_code(line);
    let mut out = Vec::new();
    let mut rest = line.as_str();
    while let Some(i) = rest.find("](") {
        let after = &rest[i + 2..];
        match after.find(')') {
            Some(j) => {
                out.push(after[..j].trim().to_string());
                rest = &after[j + 1..];
            }
            None => break,
        }
    }
    out
}

fn markdown_files(root: &Path) -> Vec<PathBuf> {
    let mut files = vec![root.join("README.md")];
    let mut docs: Vec<PathBuf> = fs::read_dir(root.join("docs"))
        .expect("docs/ exists")
        .map(|e| e.expect("a docs/ entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .collect();
    docs.sort();
    files.extend(docs);
    files
}

#[test]
fn relative_links_and_their_sections_exist() {
    let root = common::root();
    let mut broken = Vec::new();
    let mut checked = 0;
    // Each linked file's anchors, parsed once.
    let mut sections: HashMap<PathBuf, HashSet<String>> = HashMap::new();
    for file in markdown_files(&root) {
        let text = fs::read_to_string(&file).expect("readable markdown");
        let dir = file.parent().expect("a parent directory");
        for (k, line) in prose_lines(&text) {
            for target in link_targets(line) {
                if target.contains("://") || target.starts_with("mailto:") {
                    continue;
                }
                let (path, anchor) = match target.split_once('#') {
                    Some((p, a)) => (p, Some(a)),
                    None => (target.as_str(), None),
                };
                let dest = if path.is_empty() {
                    file.clone()
                } else {
                    dir.join(path)
                };
                checked += 1;
                let name = file.strip_prefix(&root).unwrap_or(&file).display();
                if !dest.exists() {
                    broken.push(format!("{name}:{k}: no file {target}"));
                    continue;
                }
                let Some(anchor) = anchor else { continue };
                if dest.extension().is_none_or(|e| e != "md") {
                    continue;
                }
                let known = sections.entry(dest.clone()).or_insert_with(|| {
                    anchors(&fs::read_to_string(&dest).expect("readable markdown"))
                });
                if !known.contains(anchor) {
                    broken.push(format!(
                        "{name}:{k}: no section #{anchor} in {}",
                        dest.strip_prefix(&root).unwrap_or(&dest).display()
                    ));
                }
            }
        }
    }
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
    // README and docs hold about 80 relative links; far fewer means the
    // parser stopped finding them.
    assert!(checked > 60, "only {checked} links found");
}

#[test]
fn slugs_follow_github() {
    assert_eq!(
        slug(" The medium resolution (`cases/medium.toml`): stages 1-7, M = 0.6"),
        "the-medium-resolution-casesmediumtoml-stages-1-7-m--06"
    );
    assert_eq!(slug(" Stage 4b's forcing"), "stage-4bs-forcing");
    let a = anchors("# A\n## A\n```\n# B\n```\n");
    assert!(a.contains("a") && a.contains("a-1") && !a.contains("b"));
    assert_eq!(
        link_targets("see [x](a.md#b) and `[no](c)` and [y](#z)"),
        vec!["a.md#b", "#z"]
    );
}

/// One `<!-- figures: ... -->` marker: where it is, its default file, its
/// mappings and the body rows of the table under it.
struct Marker {
    line: usize,
    file: String,
    maps: Vec<Mapping>,
    rows: Vec<Vec<String>>,
}

/// One line of a marker: a cell (row from 1) or a column, an optional file
/// of its own, its paths.
struct Mapping {
    row: Option<usize>,
    col: usize,
    file: Option<String>,
    paths: Vec<String>,
}

/// Parses the markers of a page; each is followed by the table it maps.
fn markers(text: &str) -> Result<Vec<Marker>, String> {
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::new();
    let mut k = 0;
    while k < lines.len() {
        let Some(rest) = lines[k].trim().strip_prefix("<!-- figures:") else {
            k += 1;
            continue;
        };
        let start = k + 1;
        let mut marker = Marker {
            line: start,
            file: rest.trim().to_string(),
            maps: Vec::new(),
            rows: Vec::new(),
        };
        k += 1;
        while k < lines.len() && lines[k].trim() != "-->" {
            marker
                .maps
                .push(mapping(lines[k].trim()).map_err(|e| format!("line {}: {e}", k + 1))?);
            k += 1;
        }
        if k == lines.len() {
            return Err(format!("line {start}: the marker has no closing -->"));
        }
        // The table: the first `|` line after the marker, up to the first
        // line that is not a table row; its header and separator dropped.
        let first = (k..lines.len())
            .find(|&j| lines[j].trim_start().starts_with('|'))
            .ok_or(format!("line {start}: no table after the marker"))?;
        marker.rows = lines[first..]
            .iter()
            .take_while(|l| l.trim_start().starts_with('|'))
            .skip(2)
            .map(|l| cells(l))
            .collect();
        out.push(marker);
        k = first;
    }
    Ok(out)
}

/// `cN: [FILE.json: ]paths` or `rMcN: [FILE.json: ]paths`.
fn mapping(line: &str) -> Result<Mapping, String> {
    let (at, paths) = line.split_once(": ").ok_or(format!(
        "`{line}`: expected `cN: path, ...` or `rMcN: path, ...`"
    ))?;
    let num = |s: &str| {
        s.parse::<usize>()
            .map_err(|_| format!("`{at}` is not cN or rMcN"))
    };
    let (row, col) = match at.strip_prefix('r') {
        Some(rc) => {
            let (r, c) = rc.split_once('c').ok_or(format!("`{at}` is not rMcN"))?;
            (Some(num(r)?), num(c)?)
        }
        None => (
            None,
            num(at.strip_prefix('c').ok_or(format!("`{at}` is not cN"))?)?,
        ),
    };
    let (file, paths) = match paths.split_once(".json: ") {
        Some((f, p)) => (Some(format!("{}.json", f.trim())), p),
        None => (None, paths),
    };
    let paths = paths.split(", ").map(|p| p.trim().to_string()).collect();
    Ok(Mapping {
        row,
        col,
        file,
        paths,
    })
}

/// A table row's cells, without the outer pipes.
fn cells(line: &str) -> Vec<String> {
    let t = line.trim();
    let t = t.strip_prefix('|').unwrap_or(t);
    let t = t.strip_suffix('|').unwrap_or(t);
    t.split('|').map(|c| c.trim().to_string()).collect()
}

/// The numbers written in a cell, each with its unit in the last place.
/// A `-` after a digit is a range's dash, not a sign; `1,024` is one number.
fn numbers(cell: &str) -> Vec<(f64, f64)> {
    let c: Vec<char> = cell.chars().collect();
    let mut out = Vec::new();
    let mut k = 0;
    while k < c.len() {
        let sign = (c[k] == '-' || c[k] == '\u{2212}')
            && k + 1 < c.len()
            && c[k + 1].is_ascii_digit()
            && (k == 0 || !(c[k - 1].is_alphanumeric() || c[k - 1] == '.'));
        // A digit right after a letter, a digit or `.` belongs to a name (M0.5).
        let starts = c[k].is_ascii_digit()
            && (k == 0 || !(c[k - 1].is_alphanumeric() || c[k - 1] == '.' || c[k - 1] == '_'));
        if !sign && !starts {
            k += 1;
            continue;
        }
        let mut s = String::new();
        if sign {
            s.push('-');
            k += 1;
        }
        let mut decimals: i32 = 0;
        let mut exponent: i32 = 0;
        let mut fraction = false;
        while k < c.len() {
            let ch = c[k];
            if ch.is_ascii_digit() {
                s.push(ch);
                decimals += i32::from(fraction);
            } else if ch == ','
                && !fraction
                && k + 3 < c.len()
                && c[k + 1..k + 4].iter().all(|d| d.is_ascii_digit())
                && c.get(k + 4).is_none_or(|d| !d.is_ascii_digit())
            {
                // a thousands separator
            } else if ch == '.' && !fraction && c.get(k + 1).is_some_and(|d| d.is_ascii_digit()) {
                s.push('.');
                fraction = true;
            } else {
                break;
            }
            k += 1;
        }
        if c.get(k) == Some(&'e') {
            let mut j = k + 1;
            let mut e = String::new();
            if c.get(j) == Some(&'-') || c.get(j) == Some(&'+') {
                e.push(c[j]);
                j += 1;
            }
            let digits = c[j..].iter().take_while(|d| d.is_ascii_digit()).count();
            if digits > 0 {
                e.extend(&c[j..j + digits]);
                exponent = e.parse().expect("digits");
                k = j + digits;
            }
        }
        let mantissa: f64 = s.parse().expect("a number");
        out.push((
            mantissa * 10f64.powi(exponent),
            10f64.powi(exponent - decimals),
        ));
    }
    out
}

/// The values at a path (see the module doc); nulls left out.
fn resolve(root: &Value, path: &str, row: usize) -> Result<Vec<f64>, String> {
    let (path, scale) = match path.strip_suffix('%') {
        Some(p) => (p, 100.0),
        None => (path, 1.0),
    };
    let mut here = vec![root];
    for part in path.split('.') {
        let (key, indices) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        let mut next = Vec::new();
        for v in here {
            let v = if key.is_empty() {
                v
            } else {
                v.get(key).ok_or(format!("no key `{key}` in {path}"))?
            };
            next.push(v);
        }
        for index in indices.split(']').filter(|s| !s.is_empty()) {
            let index = index.trim_start_matches('[');
            let mut expanded = Vec::new();
            for v in next {
                let arr = v
                    .as_array()
                    .ok_or(format!("`{part}` of {path} is not an array"))?;
                match index {
                    "*" => expanded.extend(arr.iter()),
                    "row" => {
                        expanded.push(arr.get(row).ok_or(format!("{path}: no element {row}"))?)
                    }
                    i => {
                        let i: usize = i.parse().map_err(|_| format!("{path}: bad index `{i}`"))?;
                        expanded.push(arr.get(i).ok_or(format!("{path}: no element {i}"))?);
                    }
                }
            }
            next = expanded;
        }
        here = next;
    }
    let mut out = Vec::new();
    for v in here {
        let leaves: Vec<&Value> = match v.as_array() {
            Some(a) => a.iter().collect(),
            None => vec![v],
        };
        for leaf in leaves {
            if leaf.is_null() {
                continue;
            }
            out.push(
                leaf.as_f64()
                    .ok_or(format!("{path} is not a number: {leaf}"))?
                    * scale,
            );
        }
    }
    Ok(out)
}

/// The mismatches of one page's tables against their summaries; the number
/// of figures checked.
fn check_figures(root: &Path, name: &str, text: &str) -> (Vec<String>, usize) {
    let mut bad = Vec::new();
    let mut checked = 0;
    let tables = match markers(text) {
        Ok(t) => t,
        Err(e) => return (vec![format!("{name}: {e}")], 0),
    };
    let mut files: HashMap<String, Value> = HashMap::new();
    let mut load = |file: &str| -> Result<Value, String> {
        if let Some(v) = files.get(file) {
            return Ok(v.clone());
        }
        let text = fs::read_to_string(root.join(file)).map_err(|e| format!("{file}: {e}"))?;
        let v: Value = serde_json::from_str(&text).map_err(|e| format!("{file}: {e}"))?;
        files.insert(file.to_string(), v.clone());
        Ok(v)
    };
    for marker in tables {
        let at = format!("{name}: the table under line {}", marker.line);
        if marker.rows.is_empty() {
            bad.push(format!("{at}: no body rows"));
        }
        for (r, row) in marker.rows.iter().enumerate() {
            for (c, cell) in row.iter().enumerate() {
                let spec = marker
                    .maps
                    .iter()
                    .find(|m| m.row == Some(r + 1) && m.col == c + 1)
                    .or_else(|| {
                        marker
                            .maps
                            .iter()
                            .find(|m| m.row.is_none() && m.col == c + 1)
                    });
                let Some(spec) = spec else { continue };
                let file = spec.file.as_ref().unwrap_or(&marker.file);
                let mut want = Vec::new();
                for path in &spec.paths {
                    match load(file).and_then(|v| resolve(&v, path, r)) {
                        Ok(vals) => want.extend(vals),
                        Err(e) => bad.push(format!("{at}, row {}, column {}: {e}", r + 1, c + 1)),
                    }
                }
                let got = numbers(cell);
                if got.len() != want.len() {
                    bad.push(format!(
                        "{at}, row {}, column {}: `{cell}` shows {} numbers, the summary {} ({want:?})",
                        r + 1,
                        c + 1,
                        got.len(),
                        want.len()
                    ));
                    continue;
                }
                for ((q, unit), v) in got.iter().zip(&want) {
                    checked += 1;
                    if (v - q).abs() > 0.5 * unit * (1.0 + 1e-9) + 1e-12 * v.abs() {
                        bad.push(format!(
                            "{at}, row {}, column {}: `{cell}` quotes {q}, the summary gives {v}",
                            r + 1,
                            c + 1
                        ));
                    }
                }
            }
        }
    }
    (bad, checked)
}

#[test]
fn quoted_figures_match_their_summaries() {
    let root = common::root();
    let mut bad = Vec::new();
    let mut checked = 0;
    for file in markdown_files(&root) {
        let text = fs::read_to_string(&file).expect("readable markdown");
        let name = file
            .strip_prefix(&root)
            .unwrap_or(&file)
            .display()
            .to_string();
        let (b, n) = check_figures(&root, &name, &text);
        bad.extend(b);
        checked += n;
    }
    assert!(
        bad.is_empty(),
        "figures that do not match their summary:\n{}",
        bad.join("\n")
    );
    // The results tables quote a few hundred figures; far fewer means the
    // markers stopped being found.
    assert!(checked > 100, "only {checked} figures checked");
}

#[test]
fn figure_checks_can_fail() {
    let summary = r#"{"rows": [{"db": 38.14, "ci": [30.99, 42.01], "t": null}, {"db": 55.9, "ci": [48.7, 59.8], "t": 30.8}], "f": 0.7292}"#;
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("s.json"), summary).unwrap();
    fs::write(dir.path().join("t.json"), r#"{"f": 0.7292}"#).unwrap();
    let page = |cells: &str| {
        format!(
            "<!-- figures: s.json\nc2: rows[row].db, rows[row].ci\nc3: rows[row].t\nr1c4: t.json: f%\n-->\n\n| M | dB | t | f |\n|---|---|---|---|\n{cells}"
        )
    };
    let good =
        page("| 0.4 | 38.1 (31.0-42.0) | - | 72.9% |\n| 0.5 | 55.9 (48.7 to 59.8) | 30.8 | |\n");
    let (bad, n) = check_figures(dir.path(), "good", &good);
    assert!(bad.is_empty(), "{bad:?}");
    assert_eq!(n, 8);
    for wrong in [
        "| 0.4 | 38.2 (31.0-42.0) | - | 72.9% |\n| 0.5 | 55.9 (48.7-59.8) | 30.8 | |\n",
        "| 0.4 | 38.1 (31.0-42.0) | 1.0 | 72.9% |\n| 0.5 | 55.9 (48.7-59.8) | 30.8 | |\n",
        "| 0.4 | 38.1 (31.0-42.0) | - | 73.0% |\n| 0.5 | 55.9 (48.7-59.8) | 30.8 | |\n",
        "| 0.4 | 38.1 | - | 72.9% |\n| 0.5 | 55.9 (48.7-59.8) | 30.8 | |\n",
    ] {
        let (bad, _) = check_figures(dir.path(), "wrong", &page(wrong));
        assert_eq!(bad.len(), 1, "{wrong}: {bad:?}");
    }
    let got = numbers("1,024 and -9.5, 7.5e-7, St 0.38-0.44 (M0.5)");
    let want = [
        (1024.0, 1.0),
        (-9.5, 0.1),
        (7.5e-7, 1e-8),
        (0.38, 0.01),
        (0.44, 0.01),
    ];
    assert_eq!(got.len(), want.len(), "{got:?}");
    for ((g, gu), (w, wu)) in got.iter().zip(want) {
        assert!(
            (g - w).abs() < 1e-12 * w.abs().max(1e-6) && (gu / wu - 1.0).abs() < 1e-9,
            "{got:?}"
        );
    }
}

/// Dates (2026-12-24), 7-digit hex words (commit hashes) and "issue N" in a
/// text, as `grep -oE '\b20[0-9]{2}-[01][0-9]-[0-3][0-9]\b|\b[0-9a-f]{7}\b|[Ii]ssue [0-9]+'`
/// counts them.
fn history_marks(text: &str) -> Vec<String> {
    let c: Vec<char> = text.chars().collect();
    let word = |k: usize| {
        c.get(k)
            .is_some_and(|ch| ch.is_alphanumeric() || *ch == '_')
    };
    let mut out = Vec::new();
    let mut k = 0;
    while k < c.len() {
        let boundary = k == 0 || !word(k - 1);
        let take = |n: usize| c.get(k..k + n).map(|s| s.iter().collect::<String>());
        let date = take(10).filter(|s| {
            let b = s.as_bytes();
            s.starts_with("20")
                && b[2..4].iter().all(u8::is_ascii_digit)
                && b[4] == b'-'
                && matches!(b[5], b'0' | b'1')
                && b[6].is_ascii_digit()
                && b[7] == b'-'
                && (b'0'..=b'3').contains(&b[8])
                && b[9].is_ascii_digit()
        });
        let hex = take(7).filter(|s| {
            s.chars()
                .all(|ch| ch.is_ascii_digit() || ('a'..='f').contains(&ch))
        });
        if let Some(d) = date.filter(|_| boundary && !word(k + 10)) {
            out.push(d);
            k += 10;
        } else if let Some(h) = hex.filter(|_| boundary && !word(k + 7)) {
            out.push(h);
            k += 7;
        } else if let Some(s) = take(6).filter(|s| s == "issue " || s == "Issue ") {
            let digits = c[k + 6..].iter().take_while(|d| d.is_ascii_digit()).count();
            if digits > 0 {
                out.push(format!(
                    "{s}{}",
                    c[k + 6..k + 6 + digits].iter().collect::<String>()
                ));
            }
            k += 6 + digits;
        } else {
            k += 1;
        }
    }
    out
}

#[test]
fn the_pages_hold_little_history() {
    // History (dates, commit hashes, issue numbers) belongs in CHANGELOG.md
    // and git; the pages describe the software as it is. A handful is left
    // for what a reader needs to find in git.
    let root = common::root();
    let mut marks = Vec::new();
    for file in markdown_files(&root) {
        let text = fs::read_to_string(&file).expect("readable markdown");
        let name = file
            .strip_prefix(&root)
            .unwrap_or(&file)
            .display()
            .to_string();
        marks.extend(
            history_marks(&text)
                .into_iter()
                .map(|m| format!("{name}: {m}")),
        );
    }
    assert!(
        marks.len() <= 10,
        "{} dates, hashes or issue numbers:\n{}",
        marks.len(),
        marks.join("\n")
    );
    assert_eq!(
        history_marks(
            "on 2026-12-24 at 1c5304e (issue 16); not 12026-12-24x, 1c5304ef or 1,000,000"
        ),
        vec!["2026-12-24", "1c5304e", "issue 16"]
    );
}
