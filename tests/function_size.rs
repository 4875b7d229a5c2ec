//! The ratchet on function size (the guide's rule: no non-test function over
//! about 80 lines or over 7 parameters without a comment saying why). Scans
//! every .rs file of the repository outside `tests/` directories, `target/`
//! and test modules (`#[cfg(test)]` items and the files they declare), with a
//! simple lexer: comments, strings and char literals blanked, then braces
//! matched. A function is an offender when its body spans more than
//! `MAX_LINES` lines (from the `fn` line to its closing brace) or it takes
//! more than `MAX_PARAMS` parameters (`self` counted, as clippy's
//! `too_many_arguments` does).
//!
//! An offender is allowed when a `// long: <reason>` comment stands among
//! the comment and attribute lines right above its `fn`, or when it is
//! listed in `tests/function_size_allow.txt` (`path::name`, one a line).
//! The test fails on any other offender, on a listed function that is no
//! longer an offender, and on a `// long:` comment above a function that is
//! not one, so the list only shrinks.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

const MAX_LINES: usize = 80;
const MAX_PARAMS: usize = 7;
const ALLOW_FILE: &str = "tests/function_size_allow.txt";

/// One function found by the scan.
#[derive(Debug, Clone, PartialEq)]
struct Func {
    name: String,
    /// 1-based line of the `fn` keyword.
    line: usize,
    lines: usize,
    params: usize,
    /// A `// long: <reason>` comment stands above it.
    marked: bool,
}

impl Func {
    fn offends(&self) -> bool {
        self.lines > MAX_LINES || self.params > MAX_PARAMS
    }
}

/// `src` with comments, string and char literals replaced by spaces
/// (newlines kept, so line numbers and columns stay).
fn blank(src: &str) -> Vec<u8> {
    let s = src.as_bytes();
    let mut out = s.to_vec();
    let mut i = 0;
    let wipe = |out: &mut Vec<u8>, a: usize, b: usize| {
        for c in &mut out[a..b.min(s.len())] {
            if *c != b'\n' {
                *c = b' ';
            }
        }
    };
    while i < s.len() {
        let c = s[i];
        let next = s.get(i + 1).copied();
        if c == b'/' && next == Some(b'/') {
            let end = s[i..]
                .iter()
                .position(|&c| c == b'\n')
                .map_or(s.len(), |p| i + p);
            wipe(&mut out, i, end);
            i = end;
        } else if c == b'/' && next == Some(b'*') {
            // Block comments nest in Rust.
            let (mut depth, mut j) = (1, i + 2);
            while j < s.len() && depth > 0 {
                if s[j] == b'/' && s.get(j + 1) == Some(&b'*') {
                    depth += 1;
                    j += 2;
                } else if s[j] == b'*' && s.get(j + 1) == Some(&b'/') {
                    depth -= 1;
                    j += 2;
                } else {
                    j += 1;
                }
            }
            wipe(&mut out, i, j);
            i = j;
        } else if let Some(len) = raw_string_len(&s[i..]).filter(|_| !ident_before(s, i)) {
            wipe(&mut out, i, i + len);
            i += len;
        } else if c == b'"' || (c == b'b' && next == Some(b'"') && !ident_before(s, i)) {
            let mut j = if c == b'b' { i + 2 } else { i + 1 };
            while j < s.len() && s[j] != b'"' {
                j += if s[j] == b'\\' { 2 } else { 1 };
            }
            wipe(&mut out, i, j + 1);
            i = j + 1;
        } else if c == b'\'' {
            // A char literal ('x', '\n', '\u{..}'), else a lifetime.
            let end = if next == Some(b'\\') {
                // An escape: the closing quote comes after the escaped
                // character ('\'' included).
                s.get(i + 3..)
                    .and_then(|t| t.iter().position(|&c| c == b'\''))
                    .map(|p| i + 3 + p)
            } else {
                let ch = src.get(i + 1..).and_then(|t| t.chars().next());
                ch.map(|ch| i + 1 + ch.len_utf8())
                    .filter(|&e| s.get(e) == Some(&b'\''))
            };
            match end {
                Some(e) => {
                    wipe(&mut out, i, e + 1);
                    i = e + 1;
                }
                None => i += 1,
            }
        } else {
            i += 1;
        }
    }
    out
}

/// Whether an identifier character precedes position `i`.
fn ident_before(s: &[u8], i: usize) -> bool {
    i > 0 && (s[i - 1].is_ascii_alphanumeric() || s[i - 1] == b'_')
}

/// The length of a raw string literal (r"..", r#".."#, br#".."#) starting
/// at `s[0]`, if one does.
fn raw_string_len(s: &[u8]) -> Option<usize> {
    let mut j = match s {
        [b'r', ..] => 1,
        [b'b', b'r', ..] => 2,
        _ => return None,
    };
    let hashes = s[j..].iter().take_while(|&&c| c == b'#').count();
    j += hashes;
    if s.get(j) != Some(&b'"') {
        return None;
    }
    let close: Vec<u8> = std::iter::once(b'"')
        .chain(std::iter::repeat_n(b'#', hashes))
        .collect();
    let body = j + 1;
    s[body..]
        .windows(close.len())
        .position(|w| w == close.as_slice())
        .map(|p| body + p + close.len())
}

/// The index of the bracket closing the one at `open` (`()`, `[]`, `{}`).
fn matching(s: &[u8], open: usize) -> Option<usize> {
    let mut depth = 0i32;
    for (k, &c) in s.iter().enumerate().skip(open) {
        match c {
            b'(' | b'[' | b'{' => depth += 1,
            b')' | b']' | b'}' => {
                depth -= 1;
                if depth == 0 {
                    return Some(k);
                }
            }
            _ => {}
        }
    }
    None
}

/// Parameters in the list between `s[a]` = '(' and `s[b]` = ')': the
/// top-level commas, nested brackets and generics' angle brackets aside.
fn count_params(s: &[u8], a: usize, b: usize) -> usize {
    let inner = &s[a + 1..b];
    if inner.iter().all(|c| c.is_ascii_whitespace()) {
        return 0;
    }
    let (mut depth, mut angle, mut commas) = (0i32, 0i32, 0usize);
    let mut last_comma = None;
    for (k, &c) in inner.iter().enumerate() {
        match c {
            b'(' | b'[' | b'{' => depth += 1,
            b')' | b']' | b'}' => depth -= 1,
            b'<' => angle += 1,
            // `->` in `impl Fn(..) -> T` closes no angle bracket.
            b'>' if k == 0 || inner[k - 1] != b'-' => angle -= 1,
            b',' if depth == 0 && angle == 0 => {
                commas += 1;
                last_comma = Some(k);
            }
            _ => {}
        }
    }
    let trailing =
        last_comma.is_some_and(|k| inner[k + 1..].iter().all(|c| c.is_ascii_whitespace()));
    commas + 1 - usize::from(trailing)
}

/// The identifier starting at `s[i]`, if any.
fn ident_at(s: &[u8], i: usize) -> &str {
    let end = s[i..]
        .iter()
        .position(|&c| !(c.is_ascii_alphanumeric() || c == b'_'))
        .map_or(s.len(), |p| i + p);
    std::str::from_utf8(&s[i..end]).unwrap_or("")
}

/// Whether `s[i..]` starts the keyword `kw` as a whole word.
fn keyword_at(s: &[u8], i: usize, kw: &str) -> bool {
    !ident_before(s, i) && ident_at(s, i) == kw
}

/// The item an attribute at `at` (`#[...]`) applies to: skips further
/// attributes and whitespace, returns the item's first index.
fn item_after_attrs(s: &[u8], mut at: usize) -> usize {
    loop {
        while at < s.len() && s[at].is_ascii_whitespace() {
            at += 1;
        }
        if s.get(at) == Some(&b'#') && s.get(at + 1) == Some(&b'[') {
            match matching(s, at + 1) {
                Some(e) => at = e + 1,
                None => return s.len(),
            }
        } else {
            return at;
        }
    }
}

/// The end (exclusive) of the item starting at `i`: its matching `}` or
/// its `;`, whichever comes first at depth 0.
fn item_end(s: &[u8], i: usize) -> usize {
    let mut k = i;
    while k < s.len() {
        match s[k] {
            b';' => return k + 1,
            b'{' | b'(' | b'[' => match matching(s, k) {
                Some(e) if s[k] == b'{' => return e + 1,
                Some(e) => k = e + 1,
                None => return s.len(),
            },
            _ => k += 1,
        }
    }
    s.len()
}

/// A source file scanned: its functions, and the modules it declares
/// under `#[cfg(test)]` (`mod name;`), whose files are test code.
#[derive(Debug, Default)]
struct Scan {
    funcs: Vec<Func>,
    test_mods: Vec<String>,
}

fn scan(src: &str) -> Scan {
    let s = blank(src);
    let raw_lines: Vec<&str> = src.lines().collect();
    let line_of = |i: usize| s[..i].iter().filter(|&&c| c == b'\n').count() + 1;
    let mut out = Scan::default();
    let mut i = 0;
    while i < s.len() {
        if s[i] == b'#' && s.get(i + 1) == Some(&b'[') {
            let close = matching(&s, i + 1).unwrap_or(s.len() - 1);
            let attr: String = String::from_utf8_lossy(&s[i + 2..close])
                .split_whitespace()
                .collect();
            if attr == "cfg(test)" || attr == "test" {
                let item = item_after_attrs(&s, close + 1);
                let end = item_end(&s, item);
                let text = String::from_utf8_lossy(&s[item..end]);
                let words: Vec<&str> = text
                    .split(|c: char| !(c.is_alphanumeric() || c == '_' || c == ';'))
                    .filter(|w| !w.is_empty())
                    .collect();
                if let Some(p) = words.iter().position(|w| *w == "mod")
                    && let Some(name) = words.get(p + 1)
                    && let Some(name) = name.strip_suffix(';')
                {
                    out.test_mods.push(name.to_string());
                }
                i = end;
                continue;
            }
            i = close + 1;
            continue;
        }
        if keyword_at(&s, i, "fn") {
            let mut k = i + 2;
            while k < s.len() && s[k].is_ascii_whitespace() {
                k += 1;
            }
            let name = ident_at(&s, k).to_string();
            k += name.len();
            // Generics, then the parameter list (macro templates such as
            // `fn $name` and `fn name = imp(..)` in macro input are not
            // functions).
            while k < s.len() && s[k].is_ascii_whitespace() {
                k += 1;
            }
            if !name.is_empty() && s.get(k) == Some(&b'<') {
                let mut angle = 0i32;
                while k < s.len() {
                    match s[k] {
                        b'<' => angle += 1,
                        b'>' if s[k - 1] != b'-' => angle -= 1,
                        _ => {}
                    }
                    k += 1;
                    if angle == 0 {
                        break;
                    }
                }
                while k < s.len() && s[k].is_ascii_whitespace() {
                    k += 1;
                }
            }
            if name.is_empty() || s.get(k) != Some(&b'(') {
                i += 2;
                continue;
            }
            let Some(close) = matching(&s, k) else { break };
            let params = count_params(&s, k, close);
            // The body, or `;` for a declaration without one.
            let mut b = close + 1;
            while b < s.len() && s[b] != b'{' && s[b] != b';' {
                b += 1;
            }
            let line = line_of(i);
            if s.get(b) == Some(&b'{') {
                let end = matching(&s, b).unwrap_or(s.len() - 1);
                out.funcs.push(Func {
                    name,
                    line,
                    lines: line_of(end) - line + 1,
                    params,
                    marked: marked_long(&raw_lines, line),
                });
                // Nested functions are scanned too: go on inside the body.
                i = b + 1;
            } else {
                if params > MAX_PARAMS {
                    out.funcs.push(Func {
                        name,
                        line,
                        lines: 1,
                        params,
                        marked: marked_long(&raw_lines, line),
                    });
                }
                i = b + 1;
            }
            continue;
        }
        i += 1;
    }
    out
}

/// Whether a `// long: <reason>` comment stands among the doc, comment
/// and attribute lines directly above line `line` (1-based).
fn marked_long(lines: &[&str], line: usize) -> bool {
    let mut l = line - 1;
    while l > 0 {
        let t = lines[l - 1].trim();
        if let Some(reason) = t.strip_prefix("// long:") {
            return !reason.trim().is_empty();
        }
        // Doc and other comments, attributes (a multi-line one ends with
        // `)]`).
        let above_part = t.starts_with("//") || t.starts_with("#[") || t.ends_with(")]");
        if !above_part {
            return false;
        }
        l -= 1;
    }
    false
}

/// Every .rs file under `dir` outside `target`, hidden directories and
/// `tests` directories.
fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("a directory entry").path())
        .collect();
    entries.sort();
    for p in entries {
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if p.is_dir() {
            if !(name.starts_with('.') || name == "target" || name == "tests") {
                rust_files(&p, out);
            }
        } else if name.ends_with(".rs") {
            out.push(p);
        }
    }
}

/// The files `path` declares as `mod name;` live in its directory (for
/// lib.rs, main.rs, mod.rs) or in the directory named after it.
fn child_files(path: &Path, name: &str) -> [PathBuf; 2] {
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("");
    let dir = if matches!(stem, "lib" | "main" | "mod") {
        path.parent().expect("a file's directory").to_path_buf()
    } else {
        path.with_extension("")
    };
    [
        dir.join(format!("{name}.rs")),
        dir.join(name).join("mod.rs"),
    ]
}

/// `path::name` of every offender of the repository that no `// long:`
/// comment allows, with its line, length and parameters; and
/// `path::name:line` of every `// long:` comment above a function that does
/// not offend.
fn offenders(root: &Path) -> (BTreeMap<String, String>, Vec<String>) {
    let mut files = Vec::new();
    rust_files(root, &mut files);
    let mut scans = Vec::new();
    let mut test_files = BTreeSet::new();
    for f in &files {
        let src = fs::read_to_string(f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        let sc = scan(&src);
        for m in &sc.test_mods {
            test_files.extend(child_files(f, m));
        }
        scans.push((f.clone(), sc));
    }
    let (mut bad, mut stale_marks) = (BTreeMap::new(), Vec::new());
    for (f, sc) in scans {
        if test_files.contains(&f) {
            continue;
        }
        let rel = f.strip_prefix(root).expect("under the root").display();
        for func in sc.funcs {
            let id = format!("{rel}::{}", func.name);
            match (func.offends(), func.marked) {
                (true, false) => {
                    let what = format!(
                        "line {}: {} lines, {} parameters",
                        func.line, func.lines, func.params
                    );
                    bad.insert(id, what);
                }
                (false, true) => stale_marks.push(format!("{id}:{}", func.line)),
                _ => {}
            }
        }
    }
    (bad, stale_marks)
}

#[test]
fn no_new_long_functions_and_the_allowlist_only_shrinks() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let allow_text = fs::read_to_string(root.join(ALLOW_FILE)).expect("the allowlist reads");
    let allowed: BTreeSet<String> = allow_text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(String::from)
        .collect();
    let (bad, stale_marks) = offenders(root);
    let new: BTreeMap<&String, &String> = bad
        .iter()
        .filter(|(id, _)| !allowed.contains(*id))
        .collect();
    let gone: Vec<&String> = allowed.iter().filter(|id| !bad.contains_key(*id)).collect();
    assert!(
        new.is_empty(),
        "functions over {MAX_LINES} lines or {MAX_PARAMS} parameters: shorten them, or say why \
         in a `// long: <reason>` comment above the fn: {new:#?}"
    );
    assert!(
        gone.is_empty(),
        "no longer over the limits: remove them from {ALLOW_FILE}: {gone:#?}"
    );
    assert!(
        stale_marks.is_empty(),
        "a `// long:` comment above a function within the limits: {stale_marks:#?}"
    );
}

/// The scanner on a source made to trip it: a long function, one of many
/// parameters, one allowed by its comment, braces in strings, comments and
/// char literals, a test module and a test function.
#[test]
fn the_scan_finds_what_it_should() {
    let long_body = "    let x = 1;\n".repeat(MAX_LINES);
    let src = format!(
        r##"
/// Doc.
pub fn long_one() {{
{long_body}}}

fn many<'a, T: Into<f64>>(a: T, b: &'a [f64], c: impl Fn(usize) -> f64,
    d: (u8, u8), e: Vec<Vec<u8>>, f: u8, g: u8, h: u8,) -> u8 {{ 0 }}

// long: a SIMD kernel's argument list
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn allowed(a: u8, b: u8, c: u8, d: u8, e: u8, f: u8, g: u8, h: u8) {{}}

fn short(s: &str) -> char {{
    let _ = "}} {{ fn fake(a, b, c, d, e, f, g, h, i) {{";
    let _ = r#"}}"#;
    /* }} fn nested_comment() {{ */
    let _ = '}}';
    let _ = '\'';
    let _: &'static str = "";
    '{{'
}}

trait T {{
    fn declared(&self, a: u8);
}}

#[cfg(test)]
mod tests {{
    fn test_helper() {{
{long_body}    }}
}}

#[cfg(test)]
mod dns_tests;
"##
    );
    let sc = scan(&src);
    let by_name = |n: &str| sc.funcs.iter().find(|f| f.name == n).cloned();
    let long = by_name("long_one").expect("long_one found");
    assert_eq!(long.lines, MAX_LINES + 2);
    assert!(long.offends() && !long.marked);
    let many = by_name("many").expect("many found");
    assert_eq!(many.params, 8);
    assert!(many.offends());
    let allowed = by_name("allowed").expect("allowed found");
    assert!(allowed.offends() && allowed.marked);
    let short = by_name("short").expect("short found");
    assert_eq!((short.params, short.lines), (1, 9));
    assert!(!short.offends());
    assert!(by_name("fake").is_none() && by_name("nested_comment").is_none());
    assert!(by_name("declared").is_none(), "a declaration within limits");
    assert!(by_name("test_helper").is_none(), "test code is skipped");
    assert_eq!(sc.test_mods, ["dns_tests"]);
}
