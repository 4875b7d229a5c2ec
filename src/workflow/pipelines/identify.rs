//! Record -> model: [`identify`] is the one identification of the project
//! (`cavity identify` and both chains call it). It holds the route rule
//! (OKID or OCID, [`Route::for_record`]), the defaults ([`IdentifySpec`])
//! and the provenance written into the model file ([`ModelMeta`]): OKID
//! (open loop) or OCID (closed loop, the indirect or the direct route) for
//! the plant's Markov parameters, then ERA for a balanced model with its
//! Hankel singular values and H-infinity error bound.

mod held_out;

use super::record::{first_row, has_feedback};
use crate::workflow::budget::{self, Budget, IdentifySizes};
use anyhow::{Context, Result, bail};
use cavity_control::era::{EraOptions, EraResult, Order, era};
use cavity_control::model_io::{ModelFile, ModelMeta};
use cavity_control::observer_order::{self, ObserverChoice};
use cavity_control::okid::{OkidOptions, ocid, ocid_indirect, okid};
use cavity_control::{StateSpace, TimeSeries};
pub use held_out::Validation;
use ndarray::{Array2, Array3};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// How OCID treats a closed-loop record.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClosedLoop {
    /// The closed loop identified from the forcing uw, the plant
    /// deconvolved from it (robust with a high-gain stabilizer).
    #[default]
    Indirect,
    /// y regressed on the measured u.
    Direct,
}

impl ClosedLoop {
    /// "indirect" or "direct", as `--ocid` and the case files spell it.
    pub const fn name(self) -> &'static str {
        match self {
            ClosedLoop::Indirect => "indirect",
            ClosedLoop::Direct => "direct",
        }
    }

    /// The route by its name; None for another name.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "indirect" => Some(ClosedLoop::Indirect),
            "direct" => Some(ClosedLoop::Direct),
            _ => None,
        }
    }
}

/// How the plant's Markov parameters come out of a record.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Route {
    /// Open loop: y on u.
    Okid,
    /// Closed loop, identified from the forcing uw and deconvolved.
    OcidIndirect,
    /// Closed loop, y regressed on the measured u.
    OcidDirect,
}

impl Route {
    /// The route rule. OCID when a feedback acted on the record: `uf`
    /// present and not identically zero. A record whose `uf` is all zero
    /// (a closed-loop layout with the controller off) carries no feedback:
    /// u = uw, the input is uncorrelated with the noise, and OKID of y on u
    /// is the right fit; OCID would regress on a controller that did
    /// nothing (the indirect route divides by a loop that is the identity).
    pub fn for_record(ts: &TimeSeries, closed_loop: ClosedLoop) -> Route {
        match (has_feedback(ts), closed_loop) {
            (false, _) => Route::Okid,
            (true, ClosedLoop::Indirect) => Route::OcidIndirect,
            (true, ClosedLoop::Direct) => Route::OcidDirect,
        }
    }

    /// "okid" or "ocid" (the model file's `method`).
    pub fn method(self) -> &'static str {
        match self {
            Route::Okid => "okid",
            _ => "ocid",
        }
    }

    /// "okid", "ocid indirect" or "ocid direct" (the model file's `route`).
    /// The observer regression this route fits on `ts`, as (input,
    /// output): y on u (OKID, direct OCID: u = uw - uf), or [y; u] on the
    /// forcing uw (indirect OCID).
    pub fn regression(self, ts: &TimeSeries) -> Result<(Array2<f64>, Array2<f64>)> {
        if self != Route::OcidIndirect {
            return Ok((ts.u.clone(), ts.y.clone()));
        }
        let uw = ts.uw.as_ref().context("closed-loop record without uw")?;
        let y = ndarray::concatenate(ndarray::Axis(1), &[ts.y.view(), ts.u.view()])?;
        Ok((uw.clone(), y))
    }

    pub fn name(self) -> &'static str {
        match self {
            Route::Okid => "okid",
            Route::OcidIndirect => "ocid indirect",
            Route::OcidDirect => "ocid direct",
        }
    }
}

/// What [`identify`] fits and how. [`IdentifySpec::new`] gives the
/// defaults, each documented at its field; the defaults live here only.
#[derive(Debug, Clone, PartialEq)]
pub struct IdentifySpec {
    /// The model order: a fixed n, or the smallest n holding a fraction of
    /// the sum of the Hankel singular values.
    pub order: Order,
    /// Observer order p (the horizon of the observer Markov parameters).
    /// None: chosen by the record ([`observer_order::choose`]: the longest
    /// horizon that predicts the record's last quarter, held out, as well as
    /// the best, within half a standard error), among horizons from the
    /// deadbeat minimum up to K (when K is given) or 4 max(4 n, 10).
    pub observer_order: Option<usize>,
    /// Number K of Markov parameters. None: max(4 n, 2 p, 20) with the p
    /// used, room for a square Hankel matrix holding the order.
    pub n_markov: Option<usize>,
    /// The OCID route for a record with feedback (default: indirect).
    pub closed_loop: ClosedLoop,
    /// Time left out at the start of the record (a switch-on transient), in
    /// the record's time unit (default 0).
    pub skip: f64,
    /// The output columns of `y` to fit, 0-based (None, the default: all).
    pub outputs: Option<Vec<usize>>,
    /// The model's sampling interval (None, the default: the record's
    /// `dt`). A chain gives its case's `sample_dt`: a DNS record's `dt` is
    /// the solver's step times the steps per sample, which can differ from
    /// it in the last bit (0.19999999999999998 for 0.2).
    pub dt: Option<f64>,
    /// The record's name, stored as the model's `source`.
    pub source: String,
    /// The memory budget the fit's sizes are checked against before
    /// anything is allocated ([`budget::check_identify`]); None (the
    /// default) checks nothing.
    pub budget: Option<Budget>,
    /// Whether [`identify`] also reports the fit on the record's last
    /// quarter ([`Identified::validation`]; one more fit on three quarters
    /// of the record). `cavity identify` and the Python package do; the
    /// chains, which validate their own way, do not (the default).
    pub validate: bool,
}

/// The order assumed for the defaults when ERA picks it by energy.
const ENERGY_ORDER_HINT: usize = 10;

impl IdentifySpec {
    /// The defaults for a model of `order` from the record named `source`.
    pub fn new(order: Order, source: impl Into<String>) -> Self {
        IdentifySpec {
            order,
            observer_order: None,
            n_markov: None,
            closed_loop: ClosedLoop::default(),
            skip: 0.0,
            outputs: None,
            dt: None,
            source: source.into(),
            budget: None,
            validate: false,
        }
    }

    /// The order the defaults scale with (10 with an energy fraction).
    fn order_hint(&self) -> usize {
        match self.order {
            Order::Fixed(n) => n,
            Order::Energy(_) => ENERGY_ORDER_HINT,
        }
    }

    /// The longest observer order the record's choice tries: K when K is
    /// given, else four times the former fixed default max(4 n, 10).
    pub fn longest_observer_order(&self) -> usize {
        self.n_markov
            .unwrap_or(4 * (4 * self.order_hint()).max(10))
            .max(1)
    }

    /// The sizes of the fit of `part` (the record's part [`fit_part`]
    /// gives), as the memory budget checks them: the longest horizon the
    /// fit may use.
    pub fn sizes(&self, part: &TimeSeries) -> IdentifySizes {
        let p = self
            .observer_order
            .unwrap_or_else(|| self.longest_observer_order());
        IdentifySizes {
            samples: part.len(),
            inputs: part.u.ncols(),
            outputs: part.n_outputs(),
            observer_order: p,
            markov: self.n_markov_for(p),
            order: match self.order {
                Order::Fixed(n) => Some(n),
                Order::Energy(_) => None,
            },
        }
    }

    /// The number of Markov parameters used with observer order `p`: as
    /// given, or enough for a square Hankel matrix with room for the order.
    pub fn n_markov_for(&self, p: usize) -> usize {
        self.n_markov
            .unwrap_or((4 * self.order_hint()).max(2 * p).max(20))
    }

    /// The observer order of `part` ([`fit_part`]'s) by `route`: as given,
    /// or chosen on the record, with the choice's figures.
    pub fn choose_observer_order(
        &self,
        part: &TimeSeries,
        route: Route,
    ) -> Result<(usize, Option<ObserverChoice>)> {
        if let Some(p) = self.observer_order {
            return Ok((p, None));
        }
        let (u, y) = route.regression(part)?;
        let cap = observer_order::largest(u.nrows(), u.ncols(), y.ncols())
            .min(self.longest_observer_order());
        if cap == 0 {
            bail!(
                "{}: {} samples are too few to choose an observer order (give --observer-order)",
                self.source,
                part.len()
            );
        }
        let ladder = observer_order::ladder(self.order_hint(), y.ncols(), cap, self.n_markov);
        let c = observer_order::choose(&u, &y, &ladder)
            .with_context(|| format!("choosing the observer order on {}", self.source))?;
        Ok((c.observer_order, Some(c)))
    }
}

/// What [`identify`] gives: the model, how it was found, its quality
/// figures and the provenance its file carries.
#[derive(Debug, Clone)]
pub struct Identified {
    /// ERA's balanced model at the spec's order, with its Hankel singular
    /// values and H-infinity error bound.
    pub model: EraResult,
    /// The plant's Markov parameters Y_0 .. Y_K the model came from.
    pub markov: Array3<f64>,
    /// The route taken (the rule of [`Route::for_record`]).
    pub route: Route,
    /// The observer order used.
    pub observer_order: usize,
    /// How the record chose it (None: given).
    pub observer_choice: Option<ObserverChoice>,
    /// The number of Markov parameters used.
    pub n_markov: usize,
    /// The regression's relative residual.
    pub relative_residual: f64,
    /// The controller's Markov parameters (OCID only).
    pub controller_markov: Option<Array3<f64>>,
    /// The model's sampling interval.
    pub dt: f64,
    /// The samples fitted (after `skip`).
    pub n_samples: usize,
    /// The model file's attributes (`hinf_bound` that of `model`).
    pub meta: ModelMeta,
    /// The fit on data it did not fit (when the spec asks).
    pub validation: Option<held_out::Validation>,
    /// What the user should know about this fit (a short observer on a
    /// noisy record).
    pub warnings: Vec<String>,
}

/// Identifies the plant in `record` as `spec` says: the rows from
/// `spec.skip` on and the columns `spec.outputs` ([`fit_part`]), the mean
/// removed, the Markov parameters by the route of [`Route::for_record`],
/// and ERA at `spec.order`.
pub fn identify(record: &TimeSeries, spec: &IdentifySpec) -> Result<Identified> {
    let ts = fit_part(record, spec)?;
    let route = Route::for_record(&ts, spec.closed_loop);
    if let Some(budget) = &spec.budget {
        budget::check_identify(&spec.sizes(&ts), budget)?;
    }
    check_bounded(&ts)?;
    let (p, choice) = spec.choose_observer_order(&ts, route)?;
    let k = spec.n_markov_for(p);
    let m = markov(&ts, p, k, route)
        .with_context(|| format!("{} on {}", route.method().to_uppercase(), spec.source))?;
    let dt = spec.dt.unwrap_or(ts.dt);
    let model = self::model(&m.markov, dt, spec.order).context("ERA")?;
    let meta = provenance(record, &ts, spec, route, (p, k), &model);
    let mut id = Identified {
        model,
        markov: m.markov,
        route,
        observer_order: p,
        observer_choice: choice,
        n_markov: k,
        relative_residual: m.relative_residual,
        controller_markov: m.controller_markov,
        dt,
        n_samples: ts.len(),
        meta,
        validation: None,
        warnings: Vec::new(),
    };
    id.warnings = held_out::warnings(spec, &id);
    if spec.validate {
        id.validation = Some(held_out::validation(&ts, spec, &id)?);
    }
    Ok(id)
}

/// The model file's attributes of a fit.
fn provenance(
    record: &TimeSeries,
    fit: &TimeSeries,
    spec: &IdentifySpec,
    route: Route,
    (p, k): (usize, usize),
    model: &EraResult,
) -> ModelMeta {
    ModelMeta {
        method: Some(route.method().into()),
        route: Some(route.name().into()),
        source: Some(spec.source.clone()),
        observer_order: Some(p),
        n_markov: Some(k),
        hinf_bound: Some(model.hinf_bound),
        y_mean: Some(output_means(fit)),
        outputs: Some(output_columns(record, spec)),
        skip: Some(spec.skip),
        // The model's y, u and dt are the record's.
        units: Some(record.meta.units.clone().unwrap_or_else(|| {
            "those of the record's y, u and time (the record states none)".to_string()
        })),
        program: Some(format!("cavity {}", env!("CARGO_PKG_VERSION"))),
        extra: Default::default(),
    }
}

/// The operating point the regressions removed, one per output: each
/// column's samples summed in order, over their number. A controller
/// designed on the model sees the sensor minus this (`y_offset`).
fn output_means(ts: &TimeSeries) -> Vec<f64> {
    let n = ts.len() as f64;
    ts.y.columns()
        .into_iter()
        .map(|c| c.iter().sum::<f64>() / n)
        .collect()
}

/// The output columns `spec` fits: as given, or all of the record's.
fn output_columns(record: &TimeSeries, spec: &IdentifySpec) -> Vec<usize> {
    spec.outputs
        .clone()
        .unwrap_or_else(|| (0..record.n_outputs()).collect())
}

/// The part of `record` that `spec` fits: the rows from `spec.skip` on
/// ([`first_row`]), the output columns `spec.outputs`. Always a copy in
/// standard layout, as the chains' fits have been: the regressions' last
/// bits depend on the arrays' layout (a record as read, borrowed, gave
/// another relative residual in the 14th digit than its copy).
pub fn fit_part(record: &TimeSeries, spec: &IdentifySpec) -> Result<TimeSeries> {
    let first = first_row(Some(spec.skip), record.dt, record.len())?;
    let q = record.n_outputs();
    let cols = output_columns(record, spec);
    if cols.is_empty() {
        bail!("--outputs: no output column chosen");
    }
    if let Some(&c) = cols.iter().find(|&&c| c >= q) {
        bail!(
            "--outputs: column {c} does not exist: {} has {q} output column(s) (0..{})",
            spec.source,
            q.saturating_sub(1)
        );
    }
    Ok(super::record::slice(record, first, &cols))
}

impl Identified {
    /// ERA again on the same Markov parameters, at another order.
    pub fn at_order(&self, order: Order) -> Result<EraResult> {
        model(&self.markov, self.dt, order).context("ERA")
    }

    /// The model file of `r` (this fit's model, or another cut of the same
    /// Markov parameters: [`Identified::at_order`], a band-limited
    /// truncation), with this fit's provenance and `r`'s `hinf_bound`.
    pub fn file_of(&self, r: &EraResult) -> ModelFile {
        ModelFile {
            sys: r.sys.clone(),
            hankel_singular_values: r.hankel_singular_values.clone(),
            markov: self.markov.clone(),
            meta: ModelMeta {
                hinf_bound: Some(r.hinf_bound),
                ..self.meta.clone()
            },
        }
    }

    /// Writes the model file of this fit's model.
    pub fn write(&self, path: &Path) -> Result<()> {
        self.file_of(&self.model)
            .write(path)
            .with_context(|| format!("cannot write the model {}", path.display()))
    }
}

/// The plant's Markov parameters from a record.
#[derive(Debug, Clone)]
pub struct Markov {
    pub markov: Array3<f64>,
    pub relative_residual: f64,
    /// The controller's Markov parameters (OCID only).
    pub controller_markov: Option<Array3<f64>>,
}

/// Largest |value| the regressions take: they square the data, and beyond
/// 1e150 the squares overflow (a diverged loop's record reached 1e294 and
/// OCID failed with "SVD did not converge").
const LARGEST_SAMPLE: f64 = 1e150;

/// Refuses a record whose values the regressions cannot square.
fn check_bounded(ts: &TimeSeries) -> Result<()> {
    let mut chans = vec![("y", &ts.y), ("u", &ts.u)];
    chans.extend(ts.uw.as_ref().map(|a| ("uw", a)));
    chans.extend(ts.uf.as_ref().map(|a| ("uf", a)));
    for (name, a) in chans {
        if let Some((row, v)) = a
            .rows()
            .into_iter()
            .enumerate()
            .find_map(|(i, r)| r.iter().find(|v| v.abs() > LARGEST_SAMPLE).map(|v| (i, *v)))
        {
            anyhow::bail!(
                "{name} reaches {v:.3e} at row {row}: the recorded loop diverged (or the units are \
                 wrong); identification needs |values| below {LARGEST_SAMPLE:e}"
            );
        }
    }
    Ok(())
}

/// OKID or OCID on the record (the mean removed), by `route`, with
/// observer order `p` and `k` Markov parameters.
fn markov(ts: &TimeSeries, p: usize, k: usize, route: Route) -> Result<Markov> {
    check_bounded(ts)?;
    let o = OkidOptions {
        observer_order: p,
        n_markov: k,
        remove_mean: true,
    };
    if route == Route::Okid {
        let r = okid(&ts.u, &ts.y, &o)?;
        return Ok(Markov {
            markov: r.markov,
            relative_residual: r.relative_residual,
            controller_markov: None,
        });
    }
    let uw = ts.uw.as_ref().context("closed-loop record without uw")?;
    let uf = ts.uf.as_ref().context("closed-loop record without uf")?;
    let r = if route == Route::OcidDirect {
        ocid(&ts.y, uw, uf, &o)?
    } else {
        ocid_indirect(&ts.y, uw, uf, &o)?
    };
    Ok(Markov {
        markov: r.plant.markov,
        relative_residual: r.plant.relative_residual,
        controller_markov: Some(r.controller_markov),
    })
}

/// A model's poles z with Im z >= 0 as continuous-time eigenvalues
/// s = ln(z) / dt: (frequency in cycles per time unit, growth rate per
/// time unit).
pub fn continuous_poles(sys: &StateSpace, dt: f64) -> Result<Vec<(f64, f64)>> {
    Ok(sys
        .poles()?
        .iter()
        .filter(|z| z.im >= 0.0)
        .map(|z| {
            let s = z.ln() / dt;
            (s.im / std::f64::consts::TAU, s.re)
        })
        .collect())
}

/// ERA on the Markov parameters: the balanced model of the given order,
/// its Hankel singular values and H-infinity error bound.
pub fn model(markov: &Array3<f64>, dt: f64, order: Order) -> Result<EraResult> {
    Ok(era(
        markov,
        dt,
        &EraOptions {
            block_rows: None,
            block_cols: None,
            order,
        },
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use cavity_control::signals::white_noise;
    use ndarray::{Array2, array};

    /// A lightly damped second-order plant driven by seeded white noise.
    fn record(n: usize) -> (Array2<f64>, Array2<f64>) {
        let sys = StateSpace::new(
            array![[1.5, -0.7], [1.0, 0.0]],
            array![[1.0], [0.0]],
            array![[0.5, 0.25]],
            array![[0.0]],
            0.1,
        )
        .unwrap();
        let u = Array2::from_shape_vec((n, 1), white_noise(n, 1.0, None, 0.1, 7)).unwrap();
        let y = sys.simulate(&u, None).unwrap() + 0.7;
        (u, y)
    }

    #[test]
    fn the_defaults_scale_with_the_order() {
        // K follows the observer order used; the record's choice tries
        // horizons up to K when K is given, else up to 4 max(4 n, 10).
        let s = IdentifySpec::new(Order::Fixed(8), "r.h5");
        assert_eq!((s.n_markov_for(16), s.longest_observer_order()), (32, 128));
        let s = IdentifySpec::new(Order::Fixed(2), "r.h5");
        assert_eq!((s.n_markov_for(5), s.longest_observer_order()), (20, 40));
        let s = IdentifySpec::new(Order::Energy(0.99), "r.h5");
        assert_eq!((s.n_markov_for(40), s.longest_observer_order()), (80, 160));
        let s = IdentifySpec {
            n_markov: Some(50),
            ..IdentifySpec::new(Order::Fixed(8), "r.h5")
        };
        assert_eq!((s.n_markov_for(7), s.longest_observer_order()), (50, 50));
        let s = IdentifySpec {
            observer_order: Some(5),
            ..IdentifySpec::new(Order::Fixed(8), "r.h5")
        };
        assert_eq!(s.n_markov_for(5), 32);
        assert_eq!(s.closed_loop, ClosedLoop::Indirect);
        assert_eq!(
            ClosedLoop::from_name(ClosedLoop::Direct.name()),
            Some(ClosedLoop::Direct)
        );
    }

    #[test]
    fn a_closed_loop_record_with_the_controller_off_is_fitted_by_okid() {
        let (u, y) = record(2000);
        let open = TimeSeries::new(0.1, y.clone(), u.clone()).unwrap();
        let off = TimeSeries::closed_loop(0.1, y.clone(), u.clone(), u.mapv(|_| 0.0)).unwrap();
        let spec = IdentifySpec::new(Order::Fixed(2), "r.h5");
        let a = identify(&open, &spec).unwrap();
        let b = identify(&off, &spec).unwrap();
        assert_eq!((a.route, b.route), (Route::Okid, Route::Okid));
        assert_eq!(a.model.sys, b.model.sys);
        assert_eq!(b.meta.method.as_deref(), Some("okid"));
        assert_eq!(b.meta.route.as_deref(), Some("okid"));
        // The operating point removed, and the defaults used, are recorded.
        let mean = y.column(0).iter().sum::<f64>() / y.nrows() as f64;
        assert_eq!(b.meta.y_mean, Some(vec![mean]));
        // A noise-free 2-state record: the record's choice is a short
        // horizon (measured 4), and K = 20 follows from it.
        assert!(b.observer_choice.is_some());
        assert!((2..=10).contains(&b.observer_order), "{}", b.observer_order);
        assert_eq!(
            (b.meta.observer_order, b.meta.n_markov),
            (Some(b.observer_order), Some(20))
        );
        assert_eq!(b.meta.outputs, Some(vec![0]));
        // A feedback that acted: OCID, by the route asked for.
        let uf = u.mapv(|v| 0.1 * v);
        let on = TimeSeries::closed_loop(0.1, y, &u + &uf, uf).unwrap();
        let c = identify(&on, &spec).unwrap();
        assert_eq!(c.route, Route::OcidIndirect);
        assert_eq!(c.meta.route.as_deref(), Some("ocid indirect"));
        let direct = IdentifySpec {
            closed_loop: ClosedLoop::Direct,
            ..spec
        };
        assert_eq!(identify(&on, &direct).unwrap().route, Route::OcidDirect);
    }

    #[test]
    fn skip_and_outputs_select_the_part_fitted() {
        let (u, y) = record(400);
        let y2 = ndarray::concatenate![ndarray::Axis(1), y, y.mapv(|v| 2.0 * v)];
        let ts = TimeSeries::new(0.1, y2, u).unwrap();
        let spec = IdentifySpec {
            skip: 1.0,
            outputs: Some(vec![1]),
            ..IdentifySpec::new(Order::Fixed(2), "r.h5")
        };
        let part = fit_part(&ts, &spec).unwrap();
        assert_eq!((part.len(), part.n_outputs()), (390, 1));
        assert_eq!(part.y[[0, 0]], ts.y[[10, 1]]);
        let id = identify(&ts, &spec).unwrap();
        assert_eq!((id.n_samples, id.meta.skip), (390, Some(1.0)));
        let e = fit_part(
            &ts,
            &IdentifySpec {
                outputs: Some(vec![2]),
                ..spec
            },
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("column 2 does not exist"), "{e}");
    }
}
