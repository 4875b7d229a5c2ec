//! Digital IIR filters as cascades of second-order sections (SOS).
//!
//! Butterworth low-pass, high-pass and band-pass designs come from the analogue
//! prototype (poles on the unit circle in the left half plane), the analogue
//! frequency transformation, and the bilinear transform with the band edges
//! prewarped, so the digital -3 dB points land exactly on the requested
//! frequencies. An "8th-order Butterworth band-pass" (the paper's microphone
//! filter, Section 5.1) is a 4th-order prototype: 8 poles, 4 sections.
//!
//! Sections run in transposed direct form II, which keeps only two numbers of
//! state per section and behaves well for poles near z = 1 (a 50 Hz edge at a
//! 40 kHz rate). Written here rather than taken from a crate because the
//! workspace has no maintained SOS-design crate, and the design is short.

use crate::error::{ControlError, Result};
use num_complex::Complex64;
use std::f64::consts::PI;

/// One second-order section, normalized so a0 = 1:
/// H(z) = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Biquad {
    pub b0: f64,
    pub b1: f64,
    pub b2: f64,
    pub a1: f64,
    pub a2: f64,
}

impl Biquad {
    /// Response at z (complex).
    fn response(&self, z: Complex64) -> Complex64 {
        let zi = 1.0 / z;
        let zi2 = zi * zi;
        (self.b0 + self.b1 * zi + self.b2 * zi2) / (1.0 + self.a1 * zi + self.a2 * zi2)
    }

    /// Roots of z^2 + a1 z + a2 (a first-order section has a2 = 0 and one root
    /// at 0 that is not a pole; it is left out).
    fn poles(&self) -> Vec<Complex64> {
        if self.a2 == 0.0 {
            return vec![Complex64::new(-self.a1, 0.0)];
        }
        let disc = Complex64::new(self.a1 * self.a1 - 4.0 * self.a2, 0.0).sqrt();
        vec![(-self.a1 + disc) / 2.0, (-self.a1 - disc) / 2.0]
    }
}

/// A cascade of second-order sections with its running state.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SosFilter {
    sections: Vec<Biquad>,
    /// Sampling rate the coefficients were designed for (Hz).
    fs_hz: f64,
    /// Transposed-direct-form-II state, two numbers per section.
    z: Vec<[f64; 2]>,
}

impl SosFilter {
    /// A filter from given sections, at rest.
    pub fn new(sections: Vec<Biquad>, fs_hz: f64) -> Result<Self> {
        if sections.is_empty() {
            return Err(ControlError::invalid(
                "an SOS filter needs at least one section",
            ));
        }
        if !(fs_hz.is_finite() && fs_hz > 0.0) {
            return Err(ControlError::invalid(format!(
                "sampling rate {fs_hz} Hz: it must be positive"
            )));
        }
        let n = sections.len();
        Ok(Self {
            sections,
            fs_hz,
            z: vec![[0.0; 2]; n],
        })
    }

    pub fn sections(&self) -> &[Biquad] {
        &self.sections
    }

    pub fn fs_hz(&self) -> f64 {
        self.fs_hz
    }

    /// Number of poles (the filter's order).
    pub fn order(&self) -> usize {
        self.sections
            .iter()
            .map(|s| if s.a2 == 0.0 { 1 } else { 2 })
            .sum()
    }

    /// Filters one sample.
    pub fn process(&mut self, x: f64) -> f64 {
        let mut v = x;
        for (s, z) in self.sections.iter().zip(self.z.iter_mut()) {
            let y = s.b0 * v + z[0];
            z[0] = s.b1 * v - s.a1 * y + z[1];
            z[1] = s.b2 * v - s.a2 * y;
            v = y;
        }
        v
    }

    /// Filters a whole record, continuing from the current state.
    pub fn process_slice(&mut self, x: &[f64]) -> Vec<f64> {
        x.iter().map(|&v| self.process(v)).collect()
    }

    /// Back to rest (zero state).
    pub fn reset(&mut self) {
        self.z.iter_mut().for_each(|z| *z = [0.0; 2]);
    }

    /// The running state, two numbers per section, for checkpoints.
    pub fn state(&self) -> Vec<f64> {
        self.z.iter().flat_map(|z| z.iter().copied()).collect()
    }

    /// Restores a state from [`SosFilter::state`].
    pub fn set_state(&mut self, state: &[f64]) -> Result<()> {
        if state.len() != 2 * self.z.len() {
            return Err(ControlError::Dimension(format!(
                "filter state has {} numbers; this filter has {} sections and needs {}",
                state.len(),
                self.z.len(),
                2 * self.z.len()
            )));
        }
        if state.iter().any(|v| !v.is_finite()) {
            return Err(ControlError::invalid("filter state contains NaN or Inf"));
        }
        for (z, c) in self.z.iter_mut().zip(state.chunks(2)) {
            *z = [c[0], c[1]];
        }
        Ok(())
    }

    /// Complex response at each frequency (Hz), z = exp(i 2 pi f / fs).
    pub fn freqresp(&self, freqs_hz: &[f64]) -> Vec<Complex64> {
        freqs_hz
            .iter()
            .map(|&f| {
                let z = Complex64::from_polar(1.0, 2.0 * PI * f / self.fs_hz);
                self.sections.iter().map(|s| s.response(z)).product()
            })
            .collect()
    }

    /// All poles in the z plane.
    pub fn poles(&self) -> Vec<Complex64> {
        self.sections.iter().flat_map(|s| s.poles()).collect()
    }

    /// Every pole strictly inside the unit circle.
    pub fn is_stable(&self) -> bool {
        self.poles().iter().all(|p| p.norm() < 1.0)
    }
}

/// Poles of the normalized analogue Butterworth low-pass of the given order
/// (cutoff 1 rad/s): one per conjugate pair (upper half plane), plus -1 for an
/// odd order.
fn prototype_poles(order: usize) -> (Vec<Complex64>, bool) {
    let n = order as f64;
    let pairs = (0..order / 2)
        .map(|k| {
            let theta = PI * (2.0 * k as f64 + 1.0 + n) / (2.0 * n);
            Complex64::from_polar(1.0, theta)
        })
        .map(|p| if p.im < 0.0 { p.conj() } else { p })
        .collect();
    (pairs, order % 2 == 1)
}

/// Bilinear map of one analogue pole or zero, s -> z = (2 fs + s) / (2 fs - s).
fn bilinear(s: Complex64, fs: f64) -> Complex64 {
    (2.0 * fs + s) / (2.0 * fs - s)
}

/// A section from a conjugate pole pair (given one pole) and its numerator.
fn section_from_pair(p: Complex64, b: [f64; 3]) -> Biquad {
    Biquad {
        b0: b[0],
        b1: b[1],
        b2: b[2],
        a1: -2.0 * p.re,
        a2: p.norm_sqr(),
    }
}

/// Scales every section to unit magnitude at `f_ref` so the cascade has unit
/// gain there and no section carries the whole gain (keeps the state small).
fn normalize(mut sections: Vec<Biquad>, fs: f64, f_ref: f64) -> Vec<Biquad> {
    let z = Complex64::from_polar(1.0, 2.0 * PI * f_ref / fs);
    for s in &mut sections {
        let g = s.response(z).norm();
        s.b0 /= g;
        s.b1 /= g;
        s.b2 /= g;
    }
    sections
}

fn check_design(order: usize, freqs: &[f64], fs: f64) -> Result<()> {
    if order == 0 {
        return Err(ControlError::invalid(
            "Butterworth order must be at least 1",
        ));
    }
    if !(fs.is_finite() && fs > 0.0) {
        return Err(ControlError::invalid(format!(
            "sampling rate {fs} Hz: it must be positive"
        )));
    }
    for &f in freqs {
        if !(f.is_finite() && f > 0.0 && f < fs / 2.0) {
            return Err(ControlError::invalid(format!(
                "band edge {f} Hz: it must lie strictly between 0 and the Nyquist frequency {} Hz",
                fs / 2.0
            )));
        }
    }
    Ok(())
}

/// Prewarped analogue frequency (rad/s) whose bilinear image is `f_hz`.
fn prewarp(f_hz: f64, fs: f64) -> f64 {
    2.0 * fs * (PI * f_hz / fs).tan()
}

/// Butterworth low-pass of `order` poles, -3 dB at `fc_hz`.
pub fn butter_lowpass(order: usize, fc_hz: f64, fs_hz: f64) -> Result<SosFilter> {
    check_design(order, &[fc_hz], fs_hz)?;
    let wc = prewarp(fc_hz, fs_hz);
    let (pairs, real) = prototype_poles(order);
    // Zeros at s = infinity map to z = -1.
    let mut secs: Vec<Biquad> = pairs
        .iter()
        .map(|&p| section_from_pair(bilinear(p * wc, fs_hz), [1.0, 2.0, 1.0]))
        .collect();
    if real {
        let zp = bilinear(Complex64::new(-wc, 0.0), fs_hz).re;
        secs.push(Biquad {
            b0: 1.0,
            b1: 1.0,
            b2: 0.0,
            a1: -zp,
            a2: 0.0,
        });
    }
    SosFilter::new(normalize(secs, fs_hz, 0.0), fs_hz)
}

/// Butterworth high-pass of `order` poles, -3 dB at `fc_hz`.
pub fn butter_highpass(order: usize, fc_hz: f64, fs_hz: f64) -> Result<SosFilter> {
    check_design(order, &[fc_hz], fs_hz)?;
    let wc = prewarp(fc_hz, fs_hz);
    let (pairs, real) = prototype_poles(order);
    // s -> wc / s; zeros at s = 0 map to z = 1.
    let mut secs: Vec<Biquad> = pairs
        .iter()
        .map(|&p| section_from_pair(bilinear(wc / p, fs_hz), [1.0, -2.0, 1.0]))
        .collect();
    if real {
        let zp = bilinear(Complex64::new(-wc, 0.0), fs_hz).re;
        secs.push(Biquad {
            b0: 1.0,
            b1: -1.0,
            b2: 0.0,
            a1: -zp,
            a2: 0.0,
        });
    }
    SosFilter::new(normalize(secs, fs_hz, fs_hz / 2.0), fs_hz)
}

/// Butterworth band-pass from a prototype of `prototype_order` poles (the
/// result has twice as many poles), -3 dB at `f_lo_hz` and `f_hi_hz`, unit gain
/// at the geometric centre of the prewarped edges.
pub fn butter_bandpass(
    prototype_order: usize,
    f_lo_hz: f64,
    f_hi_hz: f64,
    fs_hz: f64,
) -> Result<SosFilter> {
    check_design(prototype_order, &[f_lo_hz, f_hi_hz], fs_hz)?;
    if f_lo_hz >= f_hi_hz {
        return Err(ControlError::invalid(format!(
            "band-pass edges {f_lo_hz} Hz and {f_hi_hz} Hz: the lower must be below the upper"
        )));
    }
    let (wl, wh) = (prewarp(f_lo_hz, fs_hz), prewarp(f_hi_hz, fs_hz));
    let w0sq = wl * wh;
    let bw = wh - wl;
    // s_proto = (s^2 + w0^2) / (B s): each prototype pole p gives the two roots
    // of s^2 - p B s + w0^2 = 0. The roots from p and from conj(p) are
    // conjugates of each other, so each root with its conjugate is one real
    // section. Each section takes one zero at s = 0 (z = 1) and one at
    // infinity (z = -1): numerator 1 - z^-2.
    let (pairs, real) = prototype_poles(prototype_order);
    let mut secs = Vec::new();
    for &p in &pairs {
        let pb = p * bw;
        let disc = (pb * pb - 4.0 * w0sq).sqrt();
        for s in [(pb + disc) / 2.0, (pb - disc) / 2.0] {
            secs.push(section_from_pair(bilinear(s, fs_hz), [1.0, 0.0, -1.0]));
        }
    }
    if real {
        // A real prototype pole gives one real quadratic: s^2 + B s + w0^2.
        let pb = Complex64::new(-bw, 0.0);
        let disc = (pb * pb - 4.0 * w0sq).sqrt();
        let s = (pb + disc) / 2.0;
        if s.im.abs() > 0.0 {
            secs.push(section_from_pair(bilinear(s, fs_hz), [1.0, 0.0, -1.0]));
        } else {
            let (z1, z2) = (bilinear(s, fs_hz).re, bilinear((pb - disc) / 2.0, fs_hz).re);
            secs.push(Biquad {
                b0: 1.0,
                b1: 0.0,
                b2: -1.0,
                a1: -(z1 + z2),
                a2: z1 * z2,
            });
        }
    }
    // Unit gain where the analogue centre w0 maps to.
    let f0 = fs_hz / PI * (w0sq.sqrt() / (2.0 * fs_hz)).atan();
    SosFilter::new(normalize(secs, fs_hz, f0), fs_hz)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rustfft::FftPlanner;

    fn mag_db(f: &SosFilter, hz: f64) -> f64 {
        20.0 * f.freqresp(&[hz])[0].norm().log10()
    }

    #[test]
    fn bandpass_edges_midband_and_order() {
        let f = butter_bandpass(4, 50.0, 2000.0, 5000.0).unwrap();
        assert_eq!(f.order(), 8);
        assert_eq!(f.sections().len(), 4);
        // Prewarping puts the half-power points exactly on the edges (round-off only).
        assert!((mag_db(&f, 50.0) + 10.0 * 2f64.log10()).abs() < 1e-9);
        assert!((mag_db(&f, 2000.0) + 10.0 * 2f64.log10()).abs() < 1e-9);
        // Flat pass band: a Butterworth of this width is within 0.01 dB of unity
        // from 150 to 800 Hz (measured ripple-free, 0.002 dB at the ends).
        for hz in [150.0, 227.0, 316.0, 500.0, 800.0] {
            assert!(mag_db(&f, hz).abs() < 0.01, "{hz} Hz: {}", mag_db(&f, hz));
        }
        assert!(f.is_stable());
    }

    #[test]
    fn bandpass_rolloff_slopes() {
        // Far below Nyquist the bilinear warping is negligible, so both skirts
        // fall at the 4th-order prototype's 4 x 20 = 80 dB/decade.
        let f = butter_bandpass(4, 50.0, 2000.0, 400_000.0).unwrap();
        let lo = mag_db(&f, 5.0) - mag_db(&f, 0.5);
        assert!((lo - 80.0).abs() < 0.5, "low-side slope {lo} dB/decade");
        let hi = mag_db(&f, 20_000.0) - mag_db(&f, 40_000.0);
        let expect = 80.0 * 2f64.log10();
        assert!((hi - expect).abs() < 1.0, "high side {hi} dB/octave");
    }

    #[test]
    fn bandpass_is_the_prewarped_analogue_butterworth() {
        // Bilinear with prewarping is exact: |H(f)|^2 = 1 / (1 + X^(2n)) with
        // X = (W^2 - W0^2) / (B W) and W = 2 fs tan(pi f / fs).
        let fs = 5000.0;
        let f = butter_bandpass(4, 50.0, 2000.0, fs).unwrap();
        let (wl, wh) = (prewarp(50.0, fs), prewarp(2000.0, fs));
        for k in 1..250 {
            let hz = 10.0 * k as f64;
            let w = prewarp(hz, fs);
            let x = (w * w - wl * wh) / ((wh - wl) * w);
            let expect = 1.0 / (1.0 + x.powi(8));
            let got = f.freqresp(&[hz])[0].norm_sqr();
            // Relative to the value: round-off in the cascade.
            assert!(
                (got - expect).abs() <= 1e-9 * expect + 1e-15,
                "{hz}: {got} vs {expect}"
            );
        }
    }

    #[test]
    fn lowpass_and_highpass() {
        for order in [1, 2, 3, 5, 8] {
            let lp = butter_lowpass(order, 1000.0, 8000.0).unwrap();
            let hp = butter_highpass(order, 1000.0, 8000.0).unwrap();
            assert_eq!(lp.order(), order);
            assert_eq!(hp.order(), order);
            assert!(lp.is_stable() && hp.is_stable());
            assert!((mag_db(&lp, 1000.0) + 3.0103).abs() < 1e-3);
            assert!((mag_db(&hp, 1000.0) + 3.0103).abs() < 1e-3);
            assert!(mag_db(&lp, 1e-3).abs() < 1e-9);
            assert!(mag_db(&hp, 3999.999).abs() < 1e-6);
            // Power complementary: |LP|^2 + |HP|^2 = 1 for Butterworth pairs
            // designed at the same prewarped cutoff.
            for hz in [100.0, 700.0, 1300.0, 3000.0] {
                let (a, b) = (lp.freqresp(&[hz])[0].norm(), hp.freqresp(&[hz])[0].norm());
                assert!((a * a + b * b - 1.0).abs() < 1e-9, "{order} {hz}");
            }
        }
        // Slope of the analogue prototype well below Nyquist.
        let lp = butter_lowpass(4, 100.0, 100000.0).unwrap();
        let s = mag_db(&lp, 1000.0) - mag_db(&lp, 10000.0);
        assert!((s - 80.0).abs() < 1.5, "{s}");
    }

    #[test]
    fn impulse_response_matches_frequency_response() {
        let mut f = butter_bandpass(4, 50.0, 2000.0, 5000.0).unwrap();
        // The slowest pole (50 Hz edge) decays in about 50 ms; 2^14 samples at
        // 5 kHz is 3.3 s, so truncation is far below round-off.
        let n = 1 << 14;
        let mut h: Vec<Complex64> = (0..n)
            .map(|k| Complex64::new(f.process(if k == 0 { 1.0 } else { 0.0 }), 0.0))
            .collect();
        assert!(h[n - 1].re.abs() < 1e-14);
        FftPlanner::new().plan_fft_forward(n).process(&mut h);
        let freqs: Vec<f64> = (0..n / 2).map(|k| k as f64 * 5000.0 / n as f64).collect();
        let r = f.freqresp(&freqs);
        let err = r
            .iter()
            .zip(&h)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        assert!(err < 1e-10, "max |FFT(h) - H| = {err}");
    }

    #[test]
    fn state_roundtrip_reset_and_stability_under_long_runs() {
        let mut f = butter_bandpass(4, 50.0, 2000.0, 40000.0).unwrap();
        let x: Vec<f64> = (0..4000)
            .map(|k| ((k * 7919) % 101) as f64 - 50.0)
            .collect();
        let _ = f.process_slice(&x[..2000]);
        let saved = f.state();
        let mut g = f.clone();
        g.reset();
        assert!(g.state().iter().all(|&v| v == 0.0));
        g.set_state(&saved).unwrap();
        assert_eq!(f.process_slice(&x[2000..]), g.process_slice(&x[2000..]));
        assert!(g.set_state(&saved[1..]).is_err());
        // A band-pass has no DC gain: a long constant input decays to zero.
        f.reset();
        let y = f.process_slice(&vec![1.0; 400_000]);
        assert!(y[399_999].abs() < 1e-9, "{}", y[399_999]);
        let pmax = f.poles().iter().map(|p| p.norm()).fold(0.0, f64::max);
        assert!(pmax < 1.0 && pmax > 0.99, "{pmax}");
    }

    #[test]
    fn bad_designs_are_rejected() {
        assert!(butter_bandpass(4, 2000.0, 50.0, 5000.0).is_err());
        assert!(butter_bandpass(4, 50.0, 2600.0, 5000.0).is_err());
        assert!(butter_lowpass(0, 100.0, 5000.0).is_err());
        assert!(butter_highpass(2, -1.0, 5000.0).is_err());
    }

    #[test]
    fn odd_prototype_bandpass() {
        let f = butter_bandpass(3, 100.0, 1000.0, 8000.0).unwrap();
        assert_eq!(f.order(), 6);
        assert!(f.is_stable());
        assert!((mag_db(&f, 100.0) + 3.0103).abs() < 1e-3);
        assert!((mag_db(&f, 1000.0) + 3.0103).abs() < 1e-3);
    }
}
