//! Every file of a cavity chain's directory, by what it holds: the one place
//! that spells their names. Names are relative to the directory, as the
//! stages list them in their done markers.

use super::Settings;
use std::path::{Path, PathBuf};

/// Whose identification a model or regulator comes from: the final one,
/// or (with `refine = true`) the pilot's, which holds the loop of the
/// refined identification.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Pass {
    Final,
    Pilot,
}

impl Pass {
    /// The file-name prefix of the pass.
    pub(crate) fn prefix(self) -> &'static str {
        match self {
            Pass::Final => "",
            Pass::Pilot => "pilot-",
        }
    }
}

/// The names of a chain directory's files.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ChainFiles {
    /// ERA orders: [large, design].
    orders: [usize; 2],
    /// Order of the off-design models.
    nugap_order: usize,
}

/// A Mach number as file names spell it (`M0.6`).
pub(crate) fn mach_label(m: f64) -> String {
    format!("M{m}")
}

impl ChainFiles {
    pub(crate) fn new(s: &Settings) -> Self {
        ChainFiles {
            orders: s.orders,
            nugap_order: s.nugap_order,
        }
    }

    /// The model of `order` states of a pass.
    pub(crate) fn model(&self, pass: Pass, order: usize) -> String {
        format!("{}model-{order}.h5", pass.prefix())
    }

    /// The large model (`orders[0]` states) of a pass.
    pub(crate) fn large_model(&self, pass: Pass) -> String {
        self.model(pass, self.orders[0])
    }

    /// The design model (`orders[1]` states) of a pass.
    pub(crate) fn design_model(&self, pass: Pass) -> String {
        self.model(pass, self.orders[1])
    }

    /// The band-limited balanced truncation at the design order.
    pub(crate) fn band_model(&self, pass: Pass) -> String {
        format!("{}model-{}-band.h5", pass.prefix(), self.orders[1])
    }

    /// The off-design model identified at Mach `m` (stage `nu_gap`).
    pub(crate) fn off_design_model(&self, m: f64) -> String {
        format!("model-{}-{}.h5", mach_label(m), self.nugap_order)
    }

    /// An envelope model of `n` states at grid Mach `m`: `model` from the
    /// identification record, `heldout` from the held-out one.
    pub(crate) fn envelope_model(&self, m: f64, n: usize, what: &str) -> String {
        format!("envelope-{what}-{}-{n}.h5", mach_label(m))
    }

    /// The envelope family's candidate regulator designed at Mach `m`.
    pub(crate) fn envelope_regulator(&self, m: f64) -> String {
        format!("envelope-regulator-{}.h5", mach_label(m))
    }

    /// The LQG regulator of a pass.
    pub(crate) fn lqg(&self, pass: Pass) -> String {
        format!("{}lqg-{}.h5", pass.prefix(), self.orders[1])
    }

    /// The loop-shaping regulator (stage `robust`).
    pub(crate) fn robust(&self) -> String {
        format!("robust-{}.h5", self.orders[1])
    }

    /// The forcing linearity check's result (stage `linearity`).
    pub(crate) fn linearity(&self) -> String {
        "linearity.json".into()
    }

    /// The designed forcing of the refined identification.
    pub(crate) fn forcing_design(&self) -> String {
        "refine_forcing.json".into()
    }

    /// A figure of a pass (`hankel_singular_values`, `model_vs_spectral`).
    pub(crate) fn pass_png(&self, pass: Pass, what: &str) -> String {
        format!("{}{what}.png", pass.prefix())
    }

    /// A figure at Mach `m` (`closed_loop`, `spectra`).
    pub(crate) fn mach_png(&self, what: &str, m: f64) -> String {
        format!("{what}-{}.png", mach_label(m))
    }

    /// The directory of the DNS run `name` in the chain directory `dir`.
    pub(crate) fn run_dir(&self, dir: &Path, name: &str) -> PathBuf {
        dir.join("runs").join(name)
    }

    /// The record of the DNS run `name`, relative to the directory.
    pub(crate) fn record_name(&self, name: &str) -> String {
        format!("runs/{name}/probes.h5")
    }

    /// The record of the DNS run `name`.
    pub(crate) fn record(&self, dir: &Path, name: &str) -> PathBuf {
        self.run_dir(dir, name).join("probes.h5")
    }

    /// The last checkpoint of the DNS run `name`.
    pub(crate) fn checkpoint(&self, dir: &Path, name: &str) -> PathBuf {
        self.run_dir(dir, name).join("checkpoint.h5")
    }
}

/// The names of the chain's DNS runs.
pub(crate) mod run_names {
    use super::mach_label;

    /// The uncontrolled run at Mach `m` (stage `open_loop`).
    pub(crate) fn open(m: f64) -> String {
        format!("open-{}", mach_label(m))
    }

    /// The LQG branch at Mach `m` (stages `closed_loop_*`).
    pub(crate) fn closed(m: f64) -> String {
        format!("closed-{}", mach_label(m))
    }

    /// The loop-shaping branch at Mach `m` (stage `robust`).
    pub(crate) fn robust(m: f64) -> String {
        format!("robust-{}", mach_label(m))
    }

    /// An envelope record at Mach `m`: the identification one, or the
    /// held-out one.
    pub(crate) fn envelope_record(m: f64, held_out: bool) -> String {
        let what = if held_out { "held" } else { "id" };
        format!("envelope-{what}-{}", mach_label(m))
    }

    /// The flow at Mach `m` released from its holding regulator (open loop
    /// from the held state).
    pub(crate) fn envelope_release(m: f64) -> String {
        format!("envelope-release-{}", mach_label(m))
    }

    /// The envelope's DNS check of the family regulator designed at
    /// `design` (Mach), switched on at Mach `m`.
    pub(crate) fn envelope_check(design: f64, m: f64) -> String {
        format!("envelope-check-{}-{}", mach_label(design), mach_label(m))
    }

    /// The run `what` of a linearity check at forcing std `std`. The
    /// unforced run is the same case at every std, so it has one name and
    /// runs once.
    pub(crate) fn linearity(prefix: &str, std: f64, what: &str) -> String {
        if what == "zero" {
            format!("{prefix}-zero")
        } else {
            format!("{prefix}-{std:e}-{what}")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The names are the ones committed summaries and earlier directories
    /// hold: a change here would make a resumed chain miss its files.
    #[test]
    fn names_are_stable() {
        let f = ChainFiles {
            orders: [140, 8],
            nugap_order: 10,
        };
        assert_eq!(f.large_model(Pass::Final), "model-140.h5");
        assert_eq!(f.design_model(Pass::Pilot), "pilot-model-8.h5");
        assert_eq!(f.band_model(Pass::Final), "model-8-band.h5");
        assert_eq!(f.off_design_model(0.5), "model-M0.5-10.h5");
        assert_eq!(f.lqg(Pass::Pilot), "pilot-lqg-8.h5");
        assert_eq!(f.robust(), "robust-8.h5");
        assert_eq!(f.mach_png("spectra", 0.7), "spectra-M0.7.png");
        assert_eq!(
            f.pass_png(Pass::Pilot, "model_vs_spectral"),
            "pilot-model_vs_spectral.png"
        );
        assert_eq!(
            f.record(Path::new("D"), &run_names::open(0.6)),
            Path::new("D/runs/open-M0.6/probes.h5")
        );
        assert_eq!(run_names::linearity("lin", 0.02, "u1"), "lin-2e-2-u1");
        assert_eq!(
            f.envelope_model(0.45, 10, "heldout"),
            "envelope-heldout-M0.45-10.h5"
        );
        assert_eq!(f.envelope_regulator(0.5), "envelope-regulator-M0.5.h5");
        assert_eq!(
            run_names::envelope_record(0.45, true),
            "envelope-held-M0.45"
        );
        assert_eq!(
            run_names::envelope_check(0.5, 0.45),
            "envelope-check-M0.5-M0.45"
        );
        assert_eq!(run_names::envelope_release(0.45), "envelope-release-M0.45");
        assert_eq!(run_names::linearity("rlin", 0.02, "zero"), "rlin-zero");
    }
}
