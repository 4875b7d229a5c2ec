//! docs/case-reference.md against the parsers: for every table of the page
//! (a `### ` heading followed by a markdown table whose first column is the
//! key in backticks), the keys listed must equal the keys the parser accepts.
//!
//! The accepted keys are harvested without touching the source: an unknown
//! key `zz_unknown` is put into that table of a valid case, the case is
//! parsed by the library (or, for `[reproduce]`, by `cavity reproduce`), and
//! serde's "unknown field `zz_unknown`, expected one of `a`, `b`, ..." names
//! them. Every table is `deny_unknown_fields`, the tagged enums (`kind = ...`
//! of the forcing components and the feedback) included: serde lists the
//! variant's fields, without the tag, so the tag `kind` is added here.
//!
//! To add a table: document it under its own `### ` heading and add a line to
//! `tables()` with the heading, the case text it lives in (a valid case with
//! that table present), the path to it and the parser. E.g. once a Rijke case
//! takes `[control]`: a heading such as `### [control] (Rijke)` and
//! `t("[control] (Rijke)", format!("{}\n[control]\n", rijke()), &["control"], Rijke)`.
//! Tables that cannot be harvested this way would need a comment here; today
//! there are none (the only untyped values, the `[reproduce]` table to the
//! case parser and its `phasor_modes` entries, are typed where they are
//! read: by the chain's `Settings` and as `[[control.feedback.modes]]`).

mod common;

use common::{cavity, root, text};
use std::collections::BTreeSet;

const UNKNOWN: &str = "zz_unknown";

/// Which parser reads the case.
#[derive(Clone, Copy)]
enum Parser {
    /// `cavity_solver::case::Case::from_toml_str` (`[control]` included).
    Cavity,
    /// `cavity_solver::rijke::RijkeCase::from_toml_str`.
    Rijke,
    /// `cavity reproduce CASE --out DIR`: `[reproduce]` is an untyped table
    /// to the case parser and is read by the chain, before anything runs.
    Reproduce,
}

/// One documented table: its heading, the case text it is put in, the path
/// to it (an array is entered at its first element), the parser, and the
/// enum tag serde leaves out of its list (if any).
struct Table {
    heading: &'static str,
    case: String,
    path: &'static [&'static str],
    parser: Parser,
    tag: Option<&'static str>,
}

fn tiny() -> String {
    std::fs::read_to_string(root().join("cases/tiny.toml")).unwrap()
}

/// The tiny case with `extra` (whole tables) appended.
fn tiny_with(extra: &str) -> String {
    format!("{}\n{extra}\n", tiny())
}

fn rijke() -> String {
    std::fs::read_to_string(root().join("cases/rijke-890.toml")).unwrap()
}

fn component(body: &str) -> String {
    tiny_with(&format!("[control.forcing]\ncomponents = [{{ {body} }}]\n"))
}

fn feedback(body: &str) -> String {
    tiny_with(&format!("[control.feedback]\n{body}\n"))
}

const PHASOR: &str = "kind = \"dynamic_phasor\"\nmodes = [{ freq = 0.2, gain = 1.0, phase_deg = 0.0, \
                      tracking = { rate = 0.1, f_min = 0.1, f_max = 0.3 } }]";

fn tables() -> Vec<Table> {
    use Parser::*;
    let t = |heading, case, path, parser| Table {
        heading,
        case,
        path,
        parser,
        tag: None,
    };
    let tagged = |heading, case, path| Table {
        heading,
        case,
        path,
        parser: Cavity,
        tag: Some("kind"),
    };
    let probe = "[[probes]]\nname = \"floor\"\nx = 1.0\ny = -1.0\n";
    vec![
        t("(cavity top level)", tiny(), &[], Cavity),
        t("[flow]", tiny(), &["flow"], Cavity),
        t("[geometry]", tiny(), &["geometry"], Cavity),
        t("[grid]", tiny(), &["grid"], Cavity),
        t("[sponge]", tiny(), &["sponge"], Cavity),
        t(
            "[numerics]",
            tiny_with("[numerics]\ncfl = 1.0"),
            &["numerics"],
            Cavity,
        ),
        t("[time]", tiny(), &["time"], Cavity),
        t(
            "[actuator]",
            tiny_with("[actuator]\nwidth = 0.05"),
            &["actuator"],
            Cavity,
        ),
        t("[[probes]]", tiny_with(probe), &["probes"], Cavity),
        t("[output]", tiny(), &["output"], Cavity),
        t("[control]", tiny_with("[control]"), &["control"], Cavity),
        t(
            "[control.noise]",
            tiny_with("[control.noise]\nvariance = 1e-8\nseed = 1"),
            &["control", "noise"],
            Cavity,
        ),
        t(
            "[control.actuator]",
            tiny_with("[control.actuator]\ngain = 1.0\nomega = 6.28\nzeta = 0.3"),
            &["control", "actuator"],
            Cavity,
        ),
        t(
            "[control.forcing]",
            tiny_with("[control.forcing]\namplitude = 1.0"),
            &["control", "forcing"],
            Cavity,
        ),
        tagged(
            "[[control.forcing.components]] kind = \"impulse\"",
            component("kind = \"impulse\", amplitude = 1.0"),
            &["control", "forcing", "components"],
        ),
        tagged(
            "[[control.forcing.components]] kind = \"white_noise\"",
            component("kind = \"white_noise\", std = 1e-3, seed = 1, duration = 1.0"),
            &["control", "forcing", "components"],
        ),
        tagged(
            "[[control.forcing.components]] kind = \"shaped_noise\"",
            component(
                "kind = \"shaped_noise\", std = 1e-3, shape = [[0.1, 1.0], [1.0, 0.5]], seed = 1, \
                 duration = 1.0",
            ),
            &["control", "forcing", "components"],
        ),
        tagged(
            "[[control.forcing.components]] kind = \"chirp_linear\"",
            component(
                "kind = \"chirp_linear\", amplitude = 1.0, f0 = 0.1, f1 = 1.0, duration = 1.0",
            ),
            &["control", "forcing", "components"],
        ),
        tagged(
            "[[control.forcing.components]] kind = \"chirp_log\"",
            component("kind = \"chirp_log\", amplitude = 1.0, f0 = 0.1, f1 = 1.0, duration = 1.0"),
            &["control", "forcing", "components"],
        ),
        tagged(
            "[[control.forcing.components]] kind = \"multisine\"",
            component(
                "kind = \"multisine\", freqs = [1.0], amps = [1.0], phases_seed = 1, duration = 1.0",
            ),
            &["control", "forcing", "components"],
        ),
        tagged(
            "[control.feedback] kind = \"phase_shift\"",
            feedback("kind = \"phase_shift\"\ngain = 0.1\ndelay = 1.0"),
            &["control", "feedback"],
        ),
        tagged(
            "[control.feedback] kind = \"dynamic_phasor\"",
            feedback(PHASOR),
            &["control", "feedback"],
        ),
        t(
            "[[control.feedback.modes]]",
            feedback(PHASOR),
            &["control", "feedback", "modes"],
            Cavity,
        ),
        t(
            "[control.feedback.modes.tracking]",
            feedback(PHASOR),
            &["control", "feedback", "modes", "tracking"],
            Cavity,
        ),
        tagged(
            "[control.feedback] kind = \"lti\"",
            feedback("kind = \"lti\"\nfile = \"ctrl.h5\""),
            &["control", "feedback"],
        ),
        t(
            "[reproduce]",
            tiny_with("[reproduce]\njobs = 1"),
            &["reproduce"],
            Reproduce,
        ),
        t("(Rijke top level)", rijke(), &[], Rijke),
        t("[time] (Rijke)", rijke(), &["time"], Rijke),
    ]
}

/// The case text with `zz_unknown = 1` in the table at `path`.
fn with_unknown(case: &str, path: &[&str]) -> String {
    let mut root: toml::Table = case.parse().expect("the case text is TOML");
    let mut t = &mut root;
    for p in path {
        let v = t
            .get_mut(*p)
            .unwrap_or_else(|| panic!("no {p:?} in the case"));
        let v = match v {
            toml::Value::Array(a) => a.first_mut().expect("a non-empty array"),
            v => v,
        };
        t = match v {
            toml::Value::Table(sub) => sub,
            _ => panic!("{p:?} is not a table"),
        };
    }
    t.insert(UNKNOWN.into(), toml::Value::Integer(1));
    toml::to_string(&root).unwrap()
}

/// The error a parser gives for the case.
fn parse_error(parser: Parser, case: &str) -> String {
    match parser {
        Parser::Cavity => cavity_solver::case::Case::from_toml_str(case, "case.toml")
            .expect_err("the unknown key is refused")
            .to_string(),
        Parser::Rijke => cavity_solver::rijke::RijkeCase::from_toml_str(case, "case.toml")
            .expect_err("the unknown key is refused")
            .to_string(),
        Parser::Reproduce => {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("case.toml");
            std::fs::write(&path, case).unwrap();
            let out = dir.path().join("out");
            let o = cavity(&[
                "reproduce",
                path.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ]);
            assert!(!o.status.success(), "{}", text(&o.stdout));
            assert!(!out.exists(), "nothing is written for a bad [reproduce]");
            text(&o.stderr)
        }
    }
}

/// The keys serde says it expected: the backticked names after
/// "unknown field `zz_unknown`, expected" (forms: "one of `a`, `b`",
/// "`a` or `b`", "`a`").
fn expected_keys(message: &str) -> BTreeSet<String> {
    let needle = format!("unknown field `{UNKNOWN}`, expected ");
    let start = message
        .find(&needle)
        .unwrap_or_else(|| panic!("no unknown-field error in {message:?}"))
        + needle.len();
    let line = message[start..].lines().next().unwrap_or("");
    line.split('`')
        .skip(1)
        .step_by(2)
        .map(str::to_string)
        .collect()
}

/// Each `### ` heading of the page with the keys (first column, in
/// backticks) of the markdown table under it.
fn documented() -> Vec<(String, BTreeSet<String>)> {
    let page = std::fs::read_to_string(root().join("docs/case-reference.md")).unwrap();
    let mut out: Vec<(String, BTreeSet<String>)> = Vec::new();
    for line in page.lines() {
        if let Some(h) = line.strip_prefix("### ") {
            out.push((h.trim().to_string(), BTreeSet::new()));
        } else if line.starts_with("## ") || line.starts_with("# ") {
            // Prose sections end a table's scope.
            out.push((String::new(), BTreeSet::new()));
        } else if let Some(row) = line.strip_prefix("| `")
            && let Some((key, _)) = row.split_once('`')
            && let Some((_, keys)) = out.last_mut()
        {
            assert!(keys.insert(key.to_string()), "{key} is listed twice");
        }
    }
    out.retain(|(h, _)| !h.is_empty());
    out
}

#[test]
fn the_case_reference_lists_exactly_the_keys_each_parser_accepts() {
    let docs = documented();
    let tables = tables();
    let headings: BTreeSet<&str> = docs.iter().map(|(h, _)| h.as_str()).collect();
    let tested: BTreeSet<&str> = tables.iter().map(|t| t.heading).collect();
    assert_eq!(
        headings, tested,
        "every table of docs/case-reference.md needs a line in tables(), and every line a table"
    );
    let mut wrong = Vec::new();
    for t in &tables {
        let case = with_unknown(&t.case, t.path);
        let mut accepted = expected_keys(&parse_error(t.parser, &case));
        if let Some(tag) = t.tag {
            accepted.insert(tag.to_string());
        }
        let (_, doc) = docs.iter().find(|(h, _)| h == t.heading).unwrap();
        if *doc != accepted {
            wrong.push(format!(
                "{}: documented but not accepted {:?}; accepted but not documented {:?}",
                t.heading,
                doc.difference(&accepted).collect::<Vec<_>>(),
                accepted.difference(doc).collect::<Vec<_>>()
            ));
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

#[test]
fn every_base_case_of_the_test_is_valid() {
    // Without the unknown key each case parses, so the error above is about
    // that key alone (the `lti` file is only read when a run builds its loop).
    for t in tables() {
        match t.parser {
            Parser::Cavity | Parser::Reproduce => {
                cavity_solver::case::Case::from_toml_str(&t.case, "case.toml")
                    .unwrap_or_else(|e| panic!("{}: {e}", t.heading));
            }
            Parser::Rijke => {
                cavity_solver::rijke::RijkeCase::from_toml_str(&t.case, "case.toml")
                    .unwrap_or_else(|e| panic!("{}: {e}", t.heading));
            }
        }
    }
}
