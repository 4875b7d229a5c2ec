//! Which columns of a lab file are which signal: `--columns
//! time=NAME,y=NAME[,NAME...],u=NAME[,...][,uw=...,uf=...]`, each column a
//! header name (CSV) or dataset name (HDF5), or a 0-based column index
//! (CSV). A DAQ writes its own column names (`t_s`, `mic1_Pa`, `spk_V`)
//! and extra columns (a temperature); the mapping picks the signals and
//! leaves the rest.

use std::fmt;

/// One column: by name, or by 0-based index (CSV only).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Col {
    Name(String),
    Index(usize),
}

impl fmt::Display for Col {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Col::Name(n) => write!(f, "'{n}'"),
            Col::Index(i) => write!(f, "column {i}"),
        }
    }
}

/// The signals of a record and the columns they come from.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Columns {
    pub time: Option<Col>,
    pub y: Vec<Col>,
    pub u: Vec<Col>,
    pub uw: Vec<Col>,
    pub uf: Vec<Col>,
}

impl Columns {
    /// Parses `time=t,y=p1,p2,u=v`: a `key=` starts a signal, bare words
    /// after it add channels to it.
    pub fn parse(spec: &str) -> Result<Columns, String> {
        let mut c = Columns::default();
        let mut key: Option<String> = None;
        for word in spec.split(',').map(str::trim) {
            let value = match word.split_once('=') {
                Some((k, v)) => {
                    key = Some(k.trim().to_string());
                    v.trim()
                }
                None => word,
            };
            let Some(k) = key.as_deref() else {
                return Err(format!(
                    "--columns {spec:?}: '{word}' has no signal; expected time=, y=, u=, uw= or uf= first"
                ));
            };
            if value.is_empty() {
                return Err(format!(
                    "--columns {spec:?}: an empty column name after {k}="
                ));
            }
            let col = match value.parse::<usize>() {
                Ok(i) => Col::Index(i),
                Err(_) => Col::Name(value.to_string()),
            };
            match k {
                "time" | "t" => {
                    if c.time.replace(col).is_some() {
                        return Err(format!("--columns {spec:?}: time is given twice"));
                    }
                }
                "y" => c.y.push(col),
                "u" => c.u.push(col),
                "uw" => c.uw.push(col),
                "uf" => c.uf.push(col),
                other => {
                    return Err(format!(
                        "--columns {spec:?}: unknown signal '{other}'; expected time, y, u, uw, uf"
                    ));
                }
            }
        }
        if c.y.is_empty() {
            return Err(format!("--columns {spec:?}: no y= column"));
        }
        if c.u.is_empty() && (c.uw.is_empty() || c.uf.is_empty()) {
            return Err(format!("--columns {spec:?}: no u= column (or uw= and uf=)"));
        }
        if c.uw.len() != c.uf.len() {
            return Err(format!(
                "--columns {spec:?}: uw has {} column(s) but uf {}",
                c.uw.len(),
                c.uf.len()
            ));
        }
        Ok(c)
    }

    /// The index of `col` among a CSV's header `names`.
    pub fn index(col: &Col, names: &[String]) -> Result<usize, String> {
        match col {
            Col::Index(i) if *i < names.len().max(1) => Ok(*i),
            Col::Index(i) => Err(format!(
                "--columns: column {i} is past the last ({} columns)",
                names.len()
            )),
            Col::Name(n) => names.iter().position(|h| h == n).ok_or_else(|| {
                format!(
                    "--columns: no column '{n}'; the header names {}",
                    names.join(", ")
                )
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_and_bad_ones_say_why() {
        let c = Columns::parse("time=t_s,y=mic1_Pa,mic2_Pa,u=3").unwrap();
        assert_eq!(c.time, Some(Col::Name("t_s".into())));
        assert_eq!(
            c.y,
            vec![Col::Name("mic1_Pa".into()), Col::Name("mic2_Pa".into())]
        );
        assert_eq!(c.u, vec![Col::Index(3)]);
        let c = Columns::parse("y=p, uw=w, uf=f").unwrap();
        assert!(c.u.is_empty() && c.uw.len() == 1);
        for (spec, msg) in [
            ("p,y=q,u=r", "'p' has no signal"),
            ("y=p,u=q,v=r", "unknown signal 'v'"),
            ("u=q", "no y= column"),
            ("y=p", "no u= column"),
            ("y=p,uw=a,uf=b,c", "uw has 1 column(s) but uf 2"),
            ("time=a,time=b,y=p,u=q", "time is given twice"),
            ("y=,u=q", "an empty column name"),
        ] {
            let e = Columns::parse(spec).unwrap_err();
            assert!(e.contains(msg), "{spec}: {e}");
        }
        let names: Vec<String> = ["t", "p"].iter().map(|s| s.to_string()).collect();
        assert_eq!(Columns::index(&Col::Name("p".into()), &names), Ok(1));
        assert!(
            Columns::index(&Col::Name("x".into()), &names)
                .unwrap_err()
                .contains("the header names t, p")
        );
        assert!(Columns::index(&Col::Index(5), &names).is_err());
    }
}
