//! How a switch-on record ended, and its trace plots.

use super::Chain;
use crate::plot::{Curve, lines};
use crate::workflow::pipelines::record::col;
use crate::workflow::pipelines::stats::{db20, max_abs, rms};
use anyhow::Result;
use cavity_control::TimeSeries;
use serde::Serialize;
use std::path::Path;

/// How a switch-on record ended (all rms of the measured pressure, Pa).
#[derive(Debug, Clone, Serialize)]
pub(crate) struct Outcome {
    /// Before switch-on.
    pub(crate) limit_cycle_rms: f64,
    /// Over the last 0.2 s.
    pub(crate) tail_rms: f64,
    /// 20 log10(limit_cycle_rms / tail_rms).
    pub(crate) rms_reduction_db: f64,
    /// Settled and not growing: at least 20 dB down and the last 0.1 s no
    /// more than 2 x the 0.1 s before it (noise
    /// rms over 0.1 s fluctuates by tens of percent).
    pub(crate) stable: bool,
    /// First time after switch-on when the 10 ms running rms is within
    /// 2 x tail_rms, s (None if never).
    pub(crate) time_to_noise: Option<f64>,
    /// Largest controller demand |u|, V (the speaker clips it at the saturation).
    pub(crate) max_voltage: f64,
}

pub(crate) fn outcome(ch: &Chain, ts: &TimeSeries) -> Outcome {
    let y = col(ts, "y");
    let n_on = ch.samples(ch.s.t_on_s);
    let n = y.len();
    let tail = ch.samples(0.2);
    let half = tail / 2;
    let lc = rms(&y[..n_on]);
    let t = rms(&y[n - tail..]);
    let growing = rms(&y[n - half..]) > 2.0 * rms(&y[n - tail..n - half]);
    let red = db20(lc, t);
    let w = ch.samples(0.01);
    let ttn = (n_on + w..=n)
        .find(|&k| rms(&y[k - w..k]) <= 2.0 * t)
        .map(|k| (k - n_on) as f64 * ch.dt());
    Outcome {
        limit_cycle_rms: lc,
        tail_rms: t,
        rms_reduction_db: red,
        stable: red >= 20.0 && !growing,
        time_to_noise: ttn,
        max_voltage: max_abs(&col(ts, "u")),
    }
}

pub(crate) fn trace_png(ch: &Chain, ts: &TimeSeries, path: &Path, title: &str) -> Result<()> {
    let t = ts.time.to_vec();
    lines(
        path,
        title,
        "t (s)",
        "measured pressure (Pa)",
        false,
        false,
        &[Curve::new("p_c", t.clone(), col(ts, "y"))],
    )?;
    let vpath = path.with_file_name(format!(
        "{}_voltage.png",
        path.file_stem().and_then(|s| s.to_str()).unwrap_or("trace")
    ));
    let sat = ch.case.saturation_v;
    lines(
        &vpath,
        &format!("{title}: loudspeaker voltage"),
        "t (s)",
        "V_c (V)",
        false,
        false,
        &[
            Curve::new("V_c", t.clone(), col(ts, "u")),
            Curve::new("saturation", vec![t[0], t[t.len() - 1]], vec![sat, sat]),
        ],
    )
}
