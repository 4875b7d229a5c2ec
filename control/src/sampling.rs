//! How a record's time axis is read and checked: the time unit, a sampling
//! interval given by the user (`--dt`/`--fs`), and the tolerance a DAQ's
//! timestamps must meet to count as uniformly sampled.
//!
//! A DAQ prints its timestamps to a few decimals (6 at 3 kHz is a rounding
//! of up to 0.15% of a step) or stores them as float32 (half an ulp of
//! 10 s is 4.8e-7 s); its clock jitters. So a timestamp may stray from the
//! uniform grid `t0 + k dt` by `tolerance * dt` plus the rounding its
//! printed or stored precision allows, and no more.

/// The relative tolerance of the sampling check by default: each timestamp
/// within 0.1% of a step of the uniform grid (beyond its own rounding).
/// A clock jitter of 1e-7 s at 3 kHz is 0.03%; one dropped sample is 50%.
pub const DEFAULT_TOLERANCE: f64 = 1e-3;

/// The unit of a record's time column (and of its `dt`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeUnit {
    S,
    Ms,
    Us,
}

impl TimeUnit {
    /// Seconds per unit.
    pub fn seconds(self) -> f64 {
        match self {
            TimeUnit::S => 1.0,
            TimeUnit::Ms => 1e-3,
            TimeUnit::Us => 1e-6,
        }
    }

    /// `s`, `ms`, `us` (also `µs`), as `--time-unit` and a `units`
    /// attribute write them; None for anything else (a cavity record's
    /// nondimensional time).
    pub fn parse(s: &str) -> Option<TimeUnit> {
        match s.trim() {
            "s" | "sec" | "seconds" => Some(TimeUnit::S),
            "ms" => Some(TimeUnit::Ms),
            "us" | "µs" | "μs" => Some(TimeUnit::Us),
            _ => None,
        }
    }
}

/// How the time axis of a record is taken.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sampling {
    /// The sampling interval given by the user, in the record's time unit:
    /// it overrides the time column's steps (the column's first value is
    /// kept as the start) and replaces a missing column or `dt`.
    pub dt: Option<f64>,
    /// The unit of the record's time (None: the time dataset's `units`
    /// attribute if it names s, ms or us, else the record's own unit). The
    /// record is converted to seconds.
    pub time_unit: Option<TimeUnit>,
    /// Relative tolerance of the uniform-sampling check (see the module).
    pub tolerance: f64,
}

impl Default for Sampling {
    fn default() -> Self {
        Sampling {
            dt: None,
            time_unit: None,
            tolerance: DEFAULT_TOLERANCE,
        }
    }
}

/// Where a record's `dt` came from: what a disagreement is blamed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DtFrom {
    /// A stored `dt` (an HDF5 attribute or a MATLAB variable).
    Attribute,
    /// The time column's mean step.
    TimeColumn,
    /// `--dt` / `--fs`.
    Given,
}

/// The checks the time axis of a record gets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisCheck {
    pub tolerance: f64,
    /// The largest rounding a timestamp carries: half its printed quantum
    /// (CSV) or half a float32 ulp; 0 for float64 time.
    pub resolution: f64,
    pub dt_from: DtFrom,
}

impl Default for AxisCheck {
    fn default() -> Self {
        AxisCheck {
            tolerance: DEFAULT_TOLERANCE,
            resolution: 0.0,
            dt_from: DtFrom::Attribute,
        }
    }
}

/// The least-squares line `t ~ a + b k` through the time column: (a, b).
pub fn fitted_grid(t: &[f64]) -> (f64, f64) {
    let n = t.len() as f64;
    let km = (n - 1.0) / 2.0;
    let tm = t.iter().sum::<f64>() / n;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (k, &tk) in t.iter().enumerate() {
        let dk = k as f64 - km;
        sxy += dk * (tk - tm);
        sxx += dk * dk;
    }
    let b = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    (tm - b * km, b)
}

/// Checks the time column against a uniform grid and `dt` against the
/// column. The error says which is wrong: a row off the grid, or a `dt`
/// that disagrees with a uniform column.
pub fn check_time_axis(t: &[f64], dt: f64, check: &AxisCheck) -> Result<(), String> {
    let n = t.len();
    if n < 2 || check.dt_from == DtFrom::Given {
        return Ok(());
    }
    let (a, step) = fitted_grid(t);
    if step.is_nan() || step <= 0.0 {
        return Err(format!(
            "the time column does not increase (from {} to {} over {n} rows)",
            round_sig(t[0], 6),
            round_sig(t[n - 1], 6)
        ));
    }
    // Printed digits coarser than a hundredth of a step are taken as exact
    // (integer sample numbers), not as a licence to skip samples.
    let rounding = check.resolution.min(0.01 * step);
    let allow = check.tolerance * step + rounding;
    let off = |k: usize| t[k] - (a + k as f64 * step);
    if (0..n).any(|k| off(k).abs() > allow) {
        // Name the first step that jumps (a dropped sample), else the row
        // farthest off the grid (a drifting clock).
        // Against the median step: a gap biases the fitted one.
        let mut steps: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        steps.sort_by(f64::total_cmp);
        let typical = steps[steps.len() / 2];
        let jump = (1..n).find(|&k| ((t[k] - t[k - 1]) - typical).abs() > 2.0 * allow);
        let what = match jump {
            Some(k) => format!(
                "row {k} (time {}) is {} after row {} (time {}), but the typical step is {}",
                round_sig(t[k], 9),
                round_sig(t[k] - t[k - 1], 6),
                k - 1,
                round_sig(t[k - 1], 9),
                round_sig(typical, 6)
            ),
            None => {
                let k = (0..n)
                    .max_by(|&i, &j| off(i).abs().total_cmp(&off(j).abs()))
                    .expect("n >= 2");
                format!(
                    "row {k} (time {}) is {} ({:.3}% of a step) off the uniform grid of step {}",
                    round_sig(t[k], 9),
                    round_sig(off(k), 3),
                    100.0 * off(k).abs() / step,
                    round_sig(step, 6)
                )
            }
        };
        return Err(format!(
            "the time column is not uniformly sampled: {what}; each timestamp must lie within \
             {:.3}% of a step of the uniform grid{}. Give the sampling interval with --dt (or \
             --fs) to override the time column, loosen --sampling-tolerance, or resample the \
             record",
            100.0 * check.tolerance,
            if rounding > 0.0 {
                format!(" plus the timestamps' rounding {}", round_sig(rounding, 3))
            } else {
                String::new()
            }
        ));
    }
    // The grid's end is where a wrong dt shows: (n - 1) steps of error.
    if check.dt_from == DtFrom::Attribute && ((step - dt) * (n - 1) as f64).abs() > allow {
        return Err(format!(
            "the dt attribute is wrong: dt = {} but the time column is uniformly sampled at a \
             step of {} ({} x dt). Correct dt, or give --dt (or --fs) to set the sampling \
             interval",
            round_sig(dt, 6),
            round_sig(step, 6),
            round_sig(step / dt, 6)
        ));
    }
    Ok(())
}

/// A record's time axis as read: seconds if its unit was known.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedAxis {
    pub dt: f64,
    pub time: Vec<f64>,
    pub check: AxisCheck,
    /// The unit the record's time was in, if known (it is now seconds).
    pub unit: Option<TimeUnit>,
}

/// The time axis of `n` samples from what the file holds (`time`, a stored
/// `dt`, the rounding `resolution` of its timestamps, the time dataset's
/// `units`) and what the user gave (`s`).
pub fn resolve_axis(
    time: Option<Vec<f64>>,
    stored_dt: Option<f64>,
    n: usize,
    s: &Sampling,
    resolution: f64,
    units: Option<&str>,
) -> Result<ResolvedAxis, String> {
    if !(s.tolerance >= 0.0 && s.tolerance.is_finite()) {
        return Err(format!(
            "--sampling-tolerance {}: expected a non-negative fraction of a step",
            s.tolerance
        ));
    }
    let (dt, time, dt_from) = match (s.dt, stored_dt, time) {
        (Some(dt), _, t) => {
            if !(dt > 0.0 && dt.is_finite()) {
                return Err(format!("--dt {dt}: expected a positive sampling interval"));
            }
            let t0 = t.and_then(|t| t.first().copied()).unwrap_or(0.0);
            let grid = (0..n).map(|k| t0 + k as f64 * dt).collect();
            (dt, grid, DtFrom::Given)
        }
        (None, Some(dt), Some(t)) => (dt, t, DtFrom::Attribute),
        (None, Some(dt), None) => (
            dt,
            (0..n).map(|k| k as f64 * dt).collect(),
            DtFrom::Attribute,
        ),
        (None, None, Some(t)) if t.len() >= 2 => (fitted_grid(&t).1, t, DtFrom::TimeColumn),
        (None, None, _) => {
            return Err(
                "no sampling interval: the record has no 'dt' and no time column of at least two \
                 samples; give --dt (or --fs)"
                    .to_string(),
            );
        }
    };
    let unit = s.time_unit.or_else(|| units.and_then(TimeUnit::parse));
    let k = unit.map_or(1.0, TimeUnit::seconds);
    Ok(ResolvedAxis {
        dt: dt * k,
        time: time.into_iter().map(|t| t * k).collect(),
        check: AxisCheck {
            tolerance: s.tolerance,
            resolution: resolution * k,
            dt_from,
        },
        unit,
    })
}

/// The quantum of a printed number: 10^(exponent - decimals) ("0.000333"
/// and "3.33e-4" are both 1e-6; "12" is 1).
pub fn printed_quantum(s: &str) -> f64 {
    let s = s.trim();
    let (mant, exp) = match s.find(['e', 'E']) {
        Some(i) => (&s[..i], s[i + 1..].parse::<i32>().unwrap_or(0)),
        None => (s, 0),
    };
    let decimals = mant
        .split_once('.')
        .map_or(0, |(_, f)| f.chars().filter(|c| c.is_ascii_digit()).count());
    10f64.powi(exp - decimals as i32)
}

/// Half a float32 ulp of the largest |value|: the rounding of float32 data.
pub fn f32_resolution(values: impl IntoIterator<Item = f64>) -> f64 {
    let m = values.into_iter().fold(0.0f64, |m, v| m.max(v.abs()));
    0.5 * m * f32::EPSILON as f64
}

/// `x` rounded to `sig` significant digits, for messages (0.19999999999999998
/// prints as 0.2).
pub fn round_sig(x: f64, sig: i32) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    let mag = x.abs().log10().floor() as i32;
    let scale = 10f64.powi(sig - 1 - mag);
    let r = (x * scale).round() / scale;
    // Printing r still shows binary noise when scale is huge or tiny:
    // parse the decimal text instead.
    format!("{:.*e}", (sig - 1).max(0) as usize, r)
        .parse()
        .unwrap_or(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize, dt: f64) -> Vec<f64> {
        (0..n).map(|k| k as f64 * dt).collect()
    }

    #[test]
    fn quanta_of_printed_numbers() {
        for (s, q) in [
            ("0.000333", 1e-6),
            ("3.33e-4", 1e-6),
            ("12", 1.0),
            ("-1.5E+2", 10.0),
            ("1.23456789", 1e-8),
        ] {
            let got = printed_quantum(s);
            assert!((got - q).abs() <= 1e-12 * q, "{s}: {got}");
        }
    }

    #[test]
    fn rounded_for_messages() {
        assert_eq!(format!("{}", round_sig(0.19999999999999998, 6)), "0.2");
        assert_eq!(format!("{}", round_sig(67.94999999999786, 6)), "67.95");
        assert_eq!(format!("{}", round_sig(-3.3333333e-4, 3)), "-0.000333");
    }

    /// Timestamps printed to 6 decimals at 3 kHz: up to 0.15% of a step
    /// off, accepted once their rounding is allowed for, refused without.
    #[test]
    fn rounded_timestamps_pass_with_their_resolution() {
        let dt = 1.0 / 3000.0;
        let t: Vec<f64> = grid(3000, dt)
            .iter()
            .map(|t| (t * 1e6).round() / 1e6)
            .collect();
        let (_, step) = fitted_grid(&t);
        let strict = AxisCheck {
            tolerance: 1e-4,
            resolution: 0.0,
            dt_from: DtFrom::TimeColumn,
        };
        let e = check_time_axis(&t, step, &strict).unwrap_err();
        assert!(e.contains("not uniformly sampled"), "{e}");
        let printed = AxisCheck {
            resolution: 0.5e-6,
            ..strict
        };
        check_time_axis(&t, step, &printed).unwrap();
    }

    #[test]
    fn jitter_passes_and_a_dropped_sample_does_not() {
        let dt = 1.0 / 3000.0;
        // 1e-7 s of deterministic jitter (0.03% of a step).
        let t: Vec<f64> = grid(1000, dt)
            .iter()
            .enumerate()
            .map(|(k, t)| t + 1e-7 * ((k * 7919 % 13) as f64 / 6.0 - 1.0))
            .collect();
        check_time_axis(&t, fitted_grid(&t).1, &AxisCheck::default()).unwrap();
        let mut gap = grid(1000, dt);
        for t in &mut gap[500..] {
            *t += dt;
        }
        let e = check_time_axis(&gap, dt, &AxisCheck::default()).unwrap_err();
        assert!(
            e.contains("not uniformly sampled: row 500 (time 0.167) is 0.000666667 after row 499"),
            "{e}"
        );
    }

    #[test]
    fn a_wrong_dt_is_named_as_such() {
        let t = grid(100, 1e-3);
        let e = check_time_axis(&t, 1e-2, &AxisCheck::default()).unwrap_err();
        assert!(
            e.contains("the dt attribute is wrong: dt = 0.01 but the time column")
                && e.contains("step of 0.001 (0.1 x dt)"),
            "{e}"
        );
        // The same dt from the user is trusted.
        let given = AxisCheck {
            dt_from: DtFrom::Given,
            ..AxisCheck::default()
        };
        check_time_axis(&t, 1e-2, &given).unwrap();
    }
}
