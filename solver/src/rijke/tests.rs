use super::*;
use cavity_control::plant::Plant;
use num_complex::Complex64;

/// Growth rate (1/s) and frequency (Hz) of a growing or decaying
/// oscillation sampled every dt, from the upward zero crossings
/// (frequency) and a least-squares line through log(x^2 + (x'/omega)^2)
/// (growth; the ripple at twice the frequency averages out).
pub(crate) fn fit_growth_frequency(x: &[f64], dt: f64) -> (f64, f64) {
    let mut ups = Vec::new();
    for k in 1..x.len() {
        if x[k - 1] < 0.0 && x[k] >= 0.0 {
            ups.push((k - 1) as f64 + x[k - 1] / (x[k - 1] - x[k]));
        }
    }
    assert!(ups.len() > 4, "too few zero crossings to fit");
    let periods = (ups.len() - 1) as f64;
    let f = periods / ((ups[ups.len() - 1] - ups[0]) * dt);
    let w = 2.0 * std::f64::consts::PI * f;
    // Energy-like envelope between the first and last crossings.
    let (k0, k1) = (ups[0].ceil() as usize, ups[ups.len() - 1].floor() as usize);
    let pts: Vec<(f64, f64)> = (k0.max(1)..k1.min(x.len() - 1))
        .map(|k| {
            let dx = (x[k + 1] - x[k - 1]) / (2.0 * dt * w);
            (k as f64 * dt, (x[k] * x[k] + dx * dx).ln())
        })
        .collect();
    let n = pts.len() as f64;
    let (mt, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxy: f64 = pts.iter().map(|p| (p.0 - mt) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mt).powi(2)).sum();
    (0.5 * sxy / sxx, f)
}

fn quiet(length_mm: f64) -> RijkeCase {
    let mut c = RijkeCase::calibrated(length_mm);
    c.combustion_noise_w_m2 = 0.0;
    c.sensor_noise_pa = 0.0;
    c
}

/// Small-amplitude noise-free run: first-mode pressure amplitude sampled at 5 kHz.
fn small_amplitude_fit(case: &RijkeCase, t0: f64, t1: f64) -> (f64, f64) {
    let mut plant = RijkePlant::new(case).unwrap();
    let n = plant.modal().n_modes();
    let (k0, k1) = (
        (t0 * case.sample_rate_hz()) as usize,
        (t1 * case.sample_rate_hz()) as usize,
    );
    let mut p1 = Vec::new();
    for k in 0..k1 {
        if k >= k0 {
            p1.push(plant.modal_state()[n]);
        }
        plant.step_volts(0.0).unwrap();
    }
    fit_growth_frequency(&p1, 1.0 / case.sample_rate_hz())
}

#[test]
fn linearization_matches_small_amplitude_simulation() {
    for length in [750.0, 890.0, 1030.0] {
        let mut case = quiet(length);
        case.initial_pressure_pa = 1e-6;
        let lin = linear_modes(&Modal::new(&case)).unwrap()[0];
        // From 0.15 s the stable roots have decayed by e^-5 relative to the
        // growing one; by 0.5 s the amplitude is still 1e-3 Pa (linear).
        let (sigma, f) = small_amplitude_fit(&case, 0.15, 0.5);
        println!(
            "L = {length} mm: linear {:.4} Hz {:.4}/s; simulated {f:.4} Hz {sigma:.4}/s",
            lin.frequency_hz(),
            lin.growth_rate()
        );
        // Measured agreement: 4e-4 Hz and 2e-4 /s at all three lengths; the
        // bounds leave room for the zero-crossing and envelope fits.
        assert!(
            (f - lin.frequency_hz()).abs() < 0.01,
            "{f} vs {}",
            lin.frequency_hz()
        );
        assert!(
            (sigma - lin.growth_rate()).abs() < 0.01,
            "{sigma} vs {}",
            lin.growth_rate()
        );
    }
}

#[test]
fn substep_refinement_does_not_move_the_growth_rate() {
    let mut case = quiet(890.0);
    case.initial_pressure_pa = 1e-6;
    let (s8, f8) = small_amplitude_fit(&case, 0.15, 0.4);
    case.substeps = 32;
    let (s32, f32) = small_amplitude_fit(&case, 0.15, 0.4);
    // RK4 at 25 us is converged: measured differences 1e-4 Hz and 1e-3 /s.
    assert!(
        (f8 - f32).abs() < 0.01 && (s8 - s32).abs() < 0.05,
        "{f8} {f32} {s8} {s32}"
    );
}

#[test]
fn unstable_across_the_length_range_and_frequency_falls() {
    let mut last_f = f64::INFINITY;
    for k in 0..=28 {
        let length = 750.0 + 10.0 * k as f64;
        let modes = linear_modes(&Modal::new(&quiet(length))).unwrap();
        let m1 = modes[0];
        assert!(
            m1.growth_rate() > 5.0,
            "{length} mm: growth {}",
            m1.growth_rate()
        );
        assert!(
            m1.frequency_hz() < last_f,
            "{length} mm: frequency not falling"
        );
        last_f = m1.frequency_hz();
        // Only the fundamental is unstable (the identification expects one
        // unstable mode); the second is damped by at least 15 /s.
        for m in &modes[1..] {
            assert!(
                m.growth_rate() < -15.0,
                "{length} mm mode {}: {}",
                m.mode,
                m.growth_rate()
            );
        }
    }
    let f890 = linear_modes(&Modal::new(&quiet(890.0))).unwrap()[0].frequency_hz();
    assert!((f890 - 227.0).abs() < 1.0, "890 mm: {f890} Hz");
}

#[test]
fn frequency_follows_the_hot_half_wave_law() {
    // f L against L: for a uniform tube f L would be constant; the fixed cold
    // section makes the travel time 2 (x_f / c_c + (L - x_f) / c_h) and the
    // product f L grow with L. The linear eigenfrequency follows it within
    // the flame's small pull (measured below 0.4 %).
    let case = quiet(890.0);
    for length in [750.0, 890.0, 1030.0] {
        let l = length * 1e-3;
        let xf = case.flame_mm * 1e-3;
        let half_wave =
            0.5 / (xf / case.cold_sound_speed_m_s + (l - xf) / case.hot_sound_speed_m_s);
        let f = linear_modes(&Modal::new(&quiet(length))).unwrap()[0].frequency_hz();
        assert!(
            (f / half_wave - 1.0).abs() < 0.01,
            "{length}: {f} vs {half_wave}"
        );
    }
}

/// Settles on the limit cycle, then returns the rms and peak of the measured
/// signal and its frequency from zero crossings.
fn limit_cycle_rms(case: &RijkeCase, t_settle: f64, t_avg: f64) -> (f64, f64, f64) {
    let mut plant = RijkePlant::new(case).unwrap();
    let n0 = (t_settle * case.sample_rate_hz()) as usize;
    let n1 = (t_avg * case.sample_rate_hz()) as usize;
    for _ in 0..n0 {
        plant.step_volts(0.0).unwrap();
    }
    let mut y = Vec::with_capacity(n1);
    for _ in 0..n1 {
        y.push(plant.measure()[0]);
        plant.step_volts(0.0).unwrap();
    }
    let rms = (y.iter().map(|v| v * v).sum::<f64>() / n1 as f64).sqrt();
    let peak = y.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let (_, f) = fit_growth_frequency(&y, 1.0 / case.sample_rate_hz());
    (rms, peak, f)
}

#[test]
fn limit_cycle_is_bounded_and_independent_of_the_seed() {
    let mut rms = Vec::new();
    for seed in [1u64, 7, 12345] {
        let mut case = RijkeCase::calibrated(890.0);
        case.process_seed = seed;
        case.sensor_seed = seed + 100;
        let (r, peak, f) = limit_cycle_rms(&case, 1.2, 0.4);
        println!("seed {seed}: limit-cycle rms {r:.2} Pa, peak {peak:.2} Pa, {f:.3} Hz");
        assert!(r.is_finite() && peak < 2000.0);
        // The paper's rig oscillates at 227 Hz at 890 mm; measured 226.94 Hz.
        assert!((f - 227.0).abs() < 1.0, "limit cycle at {f} Hz");
        rms.push(r);
    }
    let mean = rms.iter().sum::<f64>() / 3.0;
    assert!(mean > 50.0, "no limit cycle: rms {mean}");
    for r in &rms {
        // Measured spread 0.1 %; the noise is 50 dB below the cycle.
        assert!((r / mean - 1.0).abs() < 0.01, "{rms:?}");
    }
}

#[test]
fn same_seed_same_record() {
    let case = RijkeCase::calibrated(890.0);
    let run = || {
        let mut p = RijkePlant::new(&case).unwrap();
        let mut y = Vec::new();
        for k in 0..500 {
            y.push(p.measure()[0]);
            p.advance(&[((k as f64) * 0.37).sin()]).unwrap();
        }
        y
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b);
    let mut other = case.clone();
    other.process_seed = 99;
    let mut p = RijkePlant::new(&other).unwrap();
    let mut c = Vec::new();
    for k in 0..500 {
        c.push(p.measure()[0]);
        p.advance(&[((k as f64) * 0.37).sin()]).unwrap();
    }
    assert_ne!(a, c);
}

/// A hand-tuned phase-shift controller: a narrow band-pass around the
/// fundamental (its phase is near zero there, and it keeps the gain off the
/// third mode, which the speaker and microphone see with opposite signs)
/// and a negative gain, so the speaker volume velocity opposes the pressure.
fn quench(case: &RijkeCase, gain_v_per_pa: f64) -> (f64, f64, f64, f64) {
    let mut plant = RijkePlant::new(case).unwrap();
    let fs = case.sample_rate_hz();
    for _ in 0..(1.2 * fs) as usize {
        plant.step_volts(0.0).unwrap();
    }
    let mut lc = 0.0;
    let n_lc = (0.2 * fs) as usize;
    for _ in 0..n_lc {
        lc += plant.measure()[0].powi(2);
        plant.step_volts(0.0).unwrap();
    }
    let lc = (lc / n_lc as f64).sqrt();
    let mut bp = cavity_control::filters::butter_bandpass(1, 150.0, 350.0, fs).unwrap();
    let (mut vmax, mut sat_samples, mut tail) = (0.0f64, 0usize, 0.0);
    let n_on = (0.6 * fs) as usize;
    let n_tail = (0.2 * fs) as usize;
    for k in 0..n_on {
        let y = plant.measure()[0];
        let v = -gain_v_per_pa * bp.process(y);
        plant.advance(&[v]).unwrap();
        vmax = vmax.max(plant.applied_voltage().abs());
        if v.abs() > case.saturation_v {
            sat_samples += 1;
        }
        if k >= n_on - n_tail {
            tail += plant.measure()[0].powi(2);
        }
    }
    (
        lc,
        (tail / n_tail as f64).sqrt(),
        vmax,
        sat_samples as f64 / fs,
    )
}

#[test]
fn saturated_speaker_can_quench_the_limit_cycle() {
    for length in [750.0, 890.0, 1030.0] {
        let case = RijkeCase::calibrated(length);
        let (lc, after, vmax, t_sat) = quench(&case, 0.05);
        let db = 20.0 * (lc / after).log10();
        println!(
            "L = {length} mm: limit cycle {lc:.1} Pa rms, controlled {after:.3} Pa rms ({db:.1} dB), max {vmax:.2} V, saturated {t_sat:.3} s"
        );
        assert!(db > 30.0, "{length} mm: only {db} dB");
        // The controller starts saturated: the cycle is larger than the
        // speaker's linear range, yet the clipped speaker still wins.
        assert!(vmax == case.saturation_v && t_sat > 0.0);
    }
}

fn case_path(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../cases")
        .join(name)
}

#[test]
fn case_files_hold_the_calibrated_rig() {
    for length in [750.0, 890.0, 1030.0] {
        let path = case_path(&format!("rijke-{length}.toml"));
        let case = RijkeCase::from_file(&path).unwrap();
        assert_eq!(case, RijkeCase::calibrated(length), "{}", path.display());
        assert_eq!(case.n_samples(), 5000);
    }
}

#[test]
fn bad_cases_name_the_file_and_the_key() {
    let good = std::fs::read_to_string(case_path("rijke-890.toml")).unwrap();
    let err = |text: &str| {
        RijkeCase::from_toml_str(text, "tube.toml")
            .unwrap_err()
            .to_string()
    };
    let e = err(&good.replace("mic_mm = 410.0", "mic_mm = 990.0"));
    assert!(
        e.contains("tube.toml") && e.contains("mic_mm") && e.contains("inside the tube"),
        "{e}"
    );
    let e = err(&good.replace("plant = \"rijke\"", "plant = \"cavity\""));
    assert!(e.contains("`plant`") && e.contains("rijke"), "{e}");
    let e = err(&format!("{good}\nflame_gain = 3.0\n"));
    assert!(e.contains("tube.toml") && e.contains("flame_gain"), "{e}");
    let e = err(&good.replace("delay_s = 0.0011\n", ""));
    assert!(e.contains("delay_s"), "{e}");
    let e = err(&good.replace("delay_s = 0.0011", "delay_s = 1e-6"));
    assert!(e.contains("delay_s") && e.contains("substep"), "{e}");
    let e = err(&good.replace("substeps = 8", "substeps = 1"));
    assert!(e.contains("substeps") && e.contains("omega h"), "{e}");
    let e = err(&good.replace("filter_high_hz = 2000.0", "filter_high_hz = 30.0"));
    assert!(e.contains("filter_low_hz"), "{e}");
    assert_eq!(case::plant_of(&good).as_deref(), Some("rijke"));
    assert_eq!(case::plant_of("mach = 0.6\n"), None);
    let e = RijkeCase::from_file("/nonexistent/rijke.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/rijke.toml"), "{e}");
}

#[test]
fn plant_interface() {
    let case = RijkeCase::calibrated(890.0);
    let mut p = RijkePlant::new(&case).unwrap();
    assert_eq!((p.n_inputs(), p.n_outputs()), (1, 1));
    assert!((p.sample_dt() - 2e-4).abs() < 1e-15);
    p.advance(&[100.0]).unwrap();
    assert_eq!(p.applied_voltage(), 4.5);
    p.advance(&[-7.0]).unwrap();
    assert_eq!(p.applied_voltage(), -4.5);
    assert!((p.time() - 4e-4).abs() < 1e-15);
    assert!(p.advance(&[1.0, 2.0]).is_err());
    assert!(p.advance(&[f64::NAN]).is_err());
}

/// The calibration table: `scripts/rijke-calibrate` runs this with --nocapture.
#[test]
fn calibration_table() {
    println!(
        "| L (mm) | f1 linear (Hz) | growth linear (1/s) | f1 simulated (Hz) | growth simulated (1/s) | f2 (Hz) | growth2 (1/s) | limit cycle (Pa rms, filtered mic) | limit cycle (Hz) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for length in [
        750.0, 790.0, 830.0, 870.0, 890.0, 910.0, 950.0, 990.0, 1030.0,
    ] {
        let mut case = quiet(length);
        let modes = linear_modes(&Modal::new(&case)).unwrap();
        case.initial_pressure_pa = 1e-6;
        let (s, f) = small_amplitude_fit(&case, 0.15, 0.5);
        let (lc, _, flc) = limit_cycle_rms(&RijkeCase::calibrated(length), 1.2, 0.2);
        println!(
            "| {length:.0} | {:.2} | {:.2} | {f:.2} | {s:.2} | {:.2} | {:.2} | {lc:.1} | {flc:.2} |",
            modes[0].frequency_hz(),
            modes[0].growth_rate(),
            modes[1].frequency_hz(),
            modes[1].growth_rate()
        );
        assert!((f - modes[0].frequency_hz()).abs() < 0.01);
    }
}

#[test]
fn combustion_noise_level_does_not_depend_on_the_substep_count() {
    // Flame gain 0: the tube is stable and the microphone shows the noise
    // response of the damped modes alone. The noise is scaled so its
    // spectrum is set per sampling interval, not per substep.
    let rms = |substeps: usize, seed: u64| {
        let mut case = RijkeCase::calibrated(890.0);
        case.flame_gain_w_m2 = 0.0;
        case.sensor_noise_pa = 0.0;
        case.initial_pressure_pa = 0.0;
        case.substeps = substeps;
        case.process_seed = seed;
        let mut p = RijkePlant::new(&case).unwrap();
        let y = p.run_open_loop(25_000).unwrap();
        (y[2500..].iter().map(|v| v * v).sum::<f64>() / 22_500.0).sqrt()
    };
    let (a, b) = (rms(8, 3), rms(32, 4));
    println!("noise-driven rms: {a:.4} Pa (8 substeps), {b:.4} Pa (32 substeps)");
    // 4.5 s against a 70 ms correlation time of the first mode: about 10 %
    // statistical spread (measured 0.265 against 0.258 Pa); a per-substep scaling error
    // would show as a factor of 2.
    assert!((a / b - 1.0).abs() < 0.25, "{a} vs {b}");
}

/// Zeros of D(s) in the right half plane by the argument principle: D has
/// its poles at the damped duct modes (left half plane) and tends to 1 on the
/// large right semicircle, so the change of arg D(i w) up the imaginary axis
/// counts the unstable eigenvalues, whichever root Newton tracked.
fn unstable_count(m: &Modal) -> i64 {
    let w_max = 4.0 * m.omega[m.n_modes() - 1];
    // Resonance half-widths are at least zeta_1 omega_1 (14 /s); a 0.5 rad/s
    // step resolves them.
    let n = (2.0 * w_max / 0.5) as usize;
    let mut total = 0.0;
    let mut prev = linear::characteristic(m, Complex64::new(0.0, -w_max));
    for k in 1..=n {
        let w = -w_max + 2.0 * w_max * k as f64 / n as f64;
        let d = linear::characteristic(m, Complex64::new(0.0, w));
        total += (d / prev).arg();
        prev = d;
    }
    // Up the imaginary axis the right half plane is on the right: clockwise.
    (-total / (2.0 * std::f64::consts::PI)).round() as i64
}

#[test]
fn argument_principle_finds_exactly_one_unstable_pair() {
    for length in [750.0, 820.0, 890.0, 960.0, 1030.0] {
        assert_eq!(
            unstable_count(&Modal::new(&quiet(length))),
            2,
            "{length} mm"
        );
    }
    // A weak flame cannot beat the damping: no unstable roots at all.
    let mut weak = quiet(890.0);
    weak.flame_gain_w_m2 = 5000.0;
    assert!(linear_modes(&Modal::new(&weak)).unwrap()[0].growth_rate() < 0.0);
    assert_eq!(unstable_count(&Modal::new(&weak)), 0);
}

#[test]
fn filtered_mic_is_the_measurement_without_sensor_noise() {
    let mut case = RijkeCase::calibrated(890.0);
    case.sensor_noise_pa = 0.0;
    let mut a = RijkePlant::new(&case).unwrap();
    case.sensor_noise_pa = 0.5;
    let mut b = RijkePlant::new(&case).unwrap();
    let mut diff2 = 0.0;
    for _ in 0..2000 {
        assert_eq!(a.measure()[0], a.filtered_mic());
        assert_eq!(a.filtered_mic(), b.filtered_mic());
        diff2 += (b.measure()[0] - b.filtered_mic()).powi(2);
        a.step_volts(0.0).unwrap();
        b.step_volts(0.0).unwrap();
    }
    // Sample std of 2000 draws of N(0, 0.5^2): within 5 % (3.2 sigma).
    let std = (diff2 / 2000.0).sqrt();
    assert!((std / 0.5 - 1.0).abs() < 0.05, "{std}");
}
