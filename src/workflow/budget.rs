//! Work bounded before it is spent: the linear-systems commands (identify,
//! validate, design, spectrum, nugap) estimate their peak memory from the
//! sizes they are given (record length, K, observer order, order, outputs,
//! grid points) and check it, and the combinations that cannot work,
//! before they allocate. Each refusal names the bound that was hit and a
//! value that fits.
//!
//! The budget is [`DEFAULT_FRACTION`] of the machine's memory (MemTotal of
//! /proc/meminfo), or `--max-memory`.
//!
//! The estimates count the dense matrices of each step, times the copies
//! the factorization makes (measured: OKID with observer order 5000 on a
//! 40,000-sample SISO record peaked at 11.8 GB, where its regression
//! matrix alone is 2.8 GB; the SVD behind the least squares copies it and
//! keeps U: about 4 such matrices, plus V).

use anyhow::{Result, bail};

/// The default budget: this fraction of the machine's memory.
pub const DEFAULT_FRACTION: f64 = 0.5;

/// Copies of a regression or Hankel matrix alive at the peak of its SVD
/// (the matrix, faer's copy, U and the workspace; see the module text).
const SVD_COPIES: f64 = 4.0;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Budget {
    pub bytes: u64,
    /// Whether it came from `--max-memory` (otherwise the default).
    pub explicit: bool,
}

/// The machine's memory in bytes (MemTotal), if /proc/meminfo says.
pub fn machine_memory() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = s.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Bytes as "1.50 GB" (decimal units, as `--max-memory` reads them).
pub fn human(bytes: f64) -> String {
    let units = [("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)];
    for (u, f) in units {
        if bytes >= f {
            return format!("{:.2} {u}", bytes / f);
        }
    }
    format!("{bytes:.0} B")
}

/// `--max-memory`: a number of bytes with an optional unit (k, M, G, T:
/// powers of 1000; KiB, MiB, GiB, TiB: of 1024), e.g. `4G`, `512MiB`.
pub fn parse_bytes(s: &str) -> std::result::Result<u64, String> {
    let t = s.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.' || c == 'e' || c == 'E'))
        .unwrap_or(t.len());
    let (num, unit) = t.split_at(split);
    let x: f64 = num
        .parse()
        .map_err(|_| format!("'{s}': expected a size such as 4G, 512M or 2GiB"))?;
    let f = match unit.trim().to_ascii_lowercase().as_str() {
        "" | "b" => 1.0,
        "k" | "kb" => 1e3,
        "m" | "mb" => 1e6,
        "g" | "gb" => 1e9,
        "t" | "tb" => 1e12,
        "kib" => 1024.0,
        "mib" => 1024f64.powi(2),
        "gib" => 1024f64.powi(3),
        "tib" => 1024f64.powi(4),
        u => {
            return Err(format!(
                "'{s}': unknown unit '{u}' (use k, M, G, T or KiB, MiB, GiB, TiB)"
            ));
        }
    };
    let b = x * f;
    if !(b.is_finite() && (1.0..1.8e19).contains(&b)) {
        return Err(format!("'{s}': expected a size of at least 1 byte"));
    }
    Ok(b as u64)
}

impl Budget {
    /// `--max-memory` if given, else the default fraction of the machine
    /// (8 GB if the machine's memory cannot be read).
    pub fn new(max: Option<u64>) -> Budget {
        match max {
            Some(bytes) => Budget {
                bytes,
                explicit: true,
            },
            None => Budget {
                bytes: (machine_memory().unwrap_or(16_000_000_000) as f64 * DEFAULT_FRACTION)
                    as u64,
                explicit: false,
            },
        }
    }

    fn describe(&self) -> String {
        if self.explicit {
            format!("--max-memory {}", human(self.bytes as f64))
        } else {
            format!(
                "the default budget {} (half of this machine's memory; --max-memory changes it)",
                human(self.bytes as f64)
            )
        }
    }

    /// Refuses `what` if its estimate `bytes` is above the budget; `fits`
    /// says which smaller sizes would do.
    pub fn check(&self, what: &str, bytes: f64, fits: impl FnOnce() -> String) -> Result<()> {
        if bytes > self.bytes as f64 {
            bail!(
                "{what} needs about {} of memory, above {}: refused before allocating; {}",
                human(bytes),
                self.describe(),
                fits()
            );
        }
        Ok(())
    }
}

/// The sizes of an identification.
#[derive(Debug, Clone, Copy)]
pub struct IdentifySizes {
    /// Samples of the record (after any skip).
    pub samples: usize,
    /// Plant inputs and outputs.
    pub inputs: usize,
    pub outputs: usize,
    /// Observer order P.
    pub observer_order: usize,
    /// Markov parameters K.
    pub markov: usize,
    /// The model order, when fixed (an energy fraction chooses it later).
    pub order: Option<usize>,
}

/// Bytes of the OKID regression: (N - P) rows, m + P (m + q) columns, for
/// `m` inputs and `q` outputs of the fit.
fn okid_bytes(n: usize, big_p: usize, m: usize, q: usize) -> f64 {
    let rows = n.saturating_sub(big_p) as f64;
    let cols = (m + big_p * (m + q)) as f64;
    8.0 * (SVD_COPIES * rows * cols + 2.0 * cols * cols)
}

/// Bytes of ERA on K Markov parameters of a q x m system: the Hankel
/// matrices H(0), H(1) (a q x b m, a = K / 2, b = K - a) and the SVD.
fn era_bytes(k: usize, m: usize, q: usize) -> f64 {
    let (a, b) = (k / 2, k - k / 2);
    8.0 * (SVD_COPIES + 1.0) * (a * q) as f64 * (b * m) as f64
}

/// Checks an identification's sizes against each other and its estimated
/// memory against the budget (the route's regressions are the plant's,
/// and for a closed-loop record also the controller's: the same sizes with
/// inputs and outputs swapped).
pub fn check_identify(s: &IdentifySizes, budget: &Budget) -> Result<()> {
    let (n, m, q, big_p, k) = (
        s.samples,
        s.inputs.max(1),
        s.outputs.max(1),
        s.observer_order,
        s.markov,
    );
    // N - P rows must hold the m + P (m + q) unknowns of each output.
    let p_max = n.saturating_sub(m) / (m + q + 1);
    if big_p == 0 || big_p > p_max {
        bail!(
            "observer order {big_p}: the record is too short: its {n} samples with {m} input(s) \
             and {q} output(s) allow at most {p_max} (N - P rows for m + P (m + q) unknowns; about a tenth of that \
             for a good fit); give --observer-order {}",
            (p_max / 10).max(1).min(p_max.max(1))
        );
    }
    if k < 2 || k >= n {
        bail!(
            "--markov {k}: the number of Markov parameters K must lie in 2..{} (below the \
             record length {n}); give e.g. --markov {}",
            n.saturating_sub(1),
            (4 * big_p).clamp(2, n.saturating_sub(1).max(2))
        );
    }
    if let Some(order) = s.order {
        // The Hankel matrix of K Markov parameters has a q rows and b m
        // columns (a = K/2 block rows): no more states than that.
        let (a, b) = (k / 2, k - k / 2);
        let most = (a * q).min(b * m);
        if order > most {
            let k_fit = 2 * order.div_ceil(q.min(m));
            bail!(
                "order {order} is above what K = {k} Markov parameters allow: their Hankel matrix \
                 is {} x {}, so at most {most} states; give --markov {k_fit} or more (below the \
                 record length {n}) or --order {most} or less",
                a * q,
                b * m
            );
        }
    }
    let fit = okid_bytes(n, big_p, m, q).max(okid_bytes(n, big_p, q, m));
    let era = era_bytes(k, m, q);
    let record = 8.0 * 4.0 * (n * (m + q)) as f64;
    let total = fit.max(era) + record;
    budget.check(
        &format!(
            "identification (N = {n}, observer order {big_p}, K = {k}: regression {}, ERA {})",
            human(fit),
            human(era)
        ),
        total,
        || {
            let room = budget.bytes as f64 - record;
            let p_fit = (1..=big_p)
                .rev()
                .find(|&p| okid_bytes(n, p, m, q).max(okid_bytes(n, p, q, m)) <= room);
            let k_fit = (2..=k)
                .rev()
                .step_by(1.max(k / 1000))
                .find(|&kk| era_bytes(kk, m, q) <= room);
            let mut s = Vec::new();
            if fit > room {
                s.push(match p_fit {
                    Some(p) => format!("--observer-order {p} fits"),
                    None => "no observer order fits: use a shorter record".into(),
                });
            }
            if era > room {
                s.push(match k_fit {
                    Some(kk) => format!("--markov {kk} fits"),
                    None => "no K fits".into(),
                });
            }
            s.join("; ")
        },
    )
}

/// Refuses a validation whose `--horizon` or `--lags` do not fit the
/// record's `samples`, or whose frequency-domain work on an n-state model
/// is above the budget (the Welch segment is clamped to the record).
pub fn check_validate(
    samples: usize,
    n: usize,
    segment: usize,
    horizon: usize,
    lags: usize,
    budget: &Budget,
) -> Result<()> {
    let segment = segment.min(samples);
    for (flag, v, most) in [
        ("--horizon", horizon, samples.saturating_sub(1)),
        ("--lags", lags, samples.saturating_sub(2)),
    ] {
        if v == 0 || v > most {
            bail!(
                "{flag} {v}: the record has {samples} samples, so {flag} must lie in 1..={most}; \
                 give e.g. {flag} {}",
                (most / 4).max(1).min(most.max(1))
            );
        }
    }
    budget.check(
        &format!("validation ({n} states, {} frequencies)", segment / 2 + 1),
        frequency_bytes(n, 1, 1, segment / 2 + 1) + 8.0 * 6.0 * samples as f64,
        || "a smaller --segment fits (memory grows with it)".into(),
    )
}

/// Refuses the frequency-domain work of `what` on models of `n` states in
/// all at `points` frequencies above the budget.
pub fn check_frequency(
    what: &str,
    n: usize,
    (q, m): (usize, usize),
    points: usize,
    budget: &Budget,
) -> Result<()> {
    let bytes = frequency_bytes(n, q, m, points);
    budget.check(
        &format!("{what} ({n} states, {points} points)"),
        bytes,
        || {
            let per = 16.0 * 2.0 * (q * m + 2) as f64;
            let fit = (budget.bytes as f64 - 16.0 * 3.0 * (n * n) as f64) / per;
            format!("--points {} fits", fit.max(2.0) as u64)
        },
    )
}

/// Refuses a regulator design on a model of `n` states (m inputs, q
/// outputs) above the budget.
pub fn check_design(n: usize, m: usize, q: usize, budget: &Budget) -> Result<()> {
    budget.check(
        &format!("a design on a {n}-state model"),
        design_bytes(n, m, q),
        || "reduce the model first (a lower --order at identify)".into(),
    )
}

/// The memory of a dense n-state model's frequency-domain work at `points`
/// frequencies with q outputs and m inputs (nu-gap, validation): a complex
/// n x n resolvent per frequency (one at a time) and the q x m responses
/// of all of them.
pub fn frequency_bytes(n: usize, q: usize, m: usize, points: usize) -> f64 {
    16.0 * (3.0 * (n * n) as f64 + 2.0 * points as f64 * (q * m + 2) as f64)
}

/// Memory of a design on an n-state model with m inputs and q outputs:
/// the Hamiltonian matrices (2n x 2n) of the two Riccati equations and
/// their Schur factors.
pub fn design_bytes(n: usize, m: usize, q: usize) -> f64 {
    let h = (2 * n) as f64;
    8.0 * (8.0 * h * h + 4.0 * (n * (m + q)) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sizes(order: usize, k: usize, big_p: usize) -> IdentifySizes {
        IdentifySizes {
            samples: 40_000,
            inputs: 1,
            outputs: 1,
            observer_order: big_p,
            markov: k,
            order: Some(order),
        }
    }

    const GB8: Budget = Budget {
        bytes: 8_000_000_000,
        explicit: true,
    };

    #[test]
    fn impossible_and_huge_identifications_are_refused_with_a_value_that_fits() {
        // K at or above the record length.
        let e = check_identify(&sizes(6, 100_000, 24), &GB8)
            .unwrap_err()
            .to_string();
        assert!(e.contains("below the record length 40000"), "{e}");
        // Order above what K allows (the Hankel matrix is 100 x 100).
        let e = check_identify(&sizes(190, 200, 760), &GB8)
            .unwrap_err()
            .to_string();
        assert!(e.contains("at most 100 states"), "{e}");
        assert!(e.contains("--markov 380"), "{e}");
        // The observer order that cannot fit the record.
        let e = check_identify(&sizes(6, 200, 20_000), &GB8)
            .unwrap_err()
            .to_string();
        assert!(e.contains("allow at most 13333"), "{e}");
        // Observer order 5000: 11.8 GB measured, above 8 GB.
        let e = check_identify(&sizes(6, 200, 5000), &GB8)
            .unwrap_err()
            .to_string();
        assert!(e.contains("refused before allocating"), "{e}");
        let p: usize = e
            .split("--observer-order ")
            .nth(1)
            .and_then(|t| t.split(' ').next())
            .and_then(|t| t.parse().ok())
            .unwrap();
        assert!(p < 5000 && p > 1000, "{e}");
        check_identify(&sizes(6, 200, p), &GB8).unwrap();
        // An ordinary one passes.
        check_identify(&sizes(20, 200, 80), &GB8).unwrap();
        // Order 1000 with the default horizons (P = 4000, K = 8000): 9.5 GB
        // measured.
        assert!(check_identify(&sizes(1000, 8000, 4000), &GB8).is_err());
    }

    #[test]
    fn validation_and_frequency_grids_are_bounded() {
        let e = check_validate(500, 4, 128, 600, 25, &GB8)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--horizon 600") && e.contains("1..=499"), "{e}");
        assert!(check_validate(500, 4, 128, 10, 500, &GB8).is_err());
        check_validate(500, 4, 1024, 10, 25, &GB8).unwrap();
        check_validate(500, 4, 128, 10, 25, &GB8).unwrap();
        let e = check_frequency("nu-gap", 20, (1, 1), 1_000_000_000_000, &GB8)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--points"), "{e}");
        check_frequency("nu-gap", 20, (1, 1), 2000, &GB8).unwrap();
        assert!(check_design(100_000, 1, 1, &GB8).is_err());
        check_design(140, 1, 1, &GB8).unwrap();
    }

    #[test]
    fn sizes_parse_with_units() {
        assert_eq!(parse_bytes("4G"), Ok(4_000_000_000));
        assert_eq!(parse_bytes("512MiB"), Ok(512 * 1024 * 1024));
        assert_eq!(parse_bytes("1000"), Ok(1000));
        assert_eq!(parse_bytes("1.5 GB"), Ok(1_500_000_000));
        assert!(parse_bytes("x").is_err());
        assert!(parse_bytes("0").is_err());
        assert!(parse_bytes("4Q").is_err());
    }
}
