//! Every relative link in README.md and docs/*.md points at a file that
//! exists and, when it names a section, at a heading of that file (GitHub's
//! anchors). The docs link into each other's sections by name, and a
//! heading renamed with a result goes stale silently otherwise.

mod common;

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
    // README and docs held 82 relative links on 2026-12-22; far fewer means
    // the parser stopped finding them.
    assert!(checked > 60, "only {checked} links found");
}

#[test]
fn slugs_follow_github() {
    assert_eq!(
        slug(" The medium resolution (`cases/medium.toml`): stages 1-7 done, 2026-12-22"),
        "the-medium-resolution-casesmediumtoml-stages-1-7-done-2026-12-22"
    );
    assert_eq!(slug(" Stage 4b's forcing"), "stage-4bs-forcing");
    let a = anchors("# A\n## A\n```\n# B\n```\n");
    assert!(a.contains("a") && a.contains("a-1") && !a.contains("b"));
    assert_eq!(
        link_targets("see [x](a.md#b) and `[no](c)` and [y](#z)"),
        vec!["a.md#b", "#z"]
    );
}
