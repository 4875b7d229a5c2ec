//! Files for Python and MATLAB users (issue 14, item 9): every dataset of a
//! record, checkpoint, snapshot, model and controller has a `units`
//! attribute; numbers are stored as numbers; a record says where its
//! probes are. Read here through libhdf5 directly, as h5py would.

use hdf5::types::{FloatSize, IntSize, TypeDescriptor};

mod common;
use common::{cavity, root, text};

fn dtype(f: &hdf5::File, name: &str) -> TypeDescriptor {
    f.attr(name)
        .unwrap_or_else(|e| panic!("attribute {name}: {e}"))
        .dtype()
        .unwrap()
        .to_descriptor()
        .unwrap()
}

fn no_dataset_without_units(p: &std::path::Path) {
    let f = hdf5::File::open(p).unwrap();
    let missing = cavity_control::h5io::datasets_without_units(&f);
    assert!(
        missing.is_empty(),
        "{}: no units on {missing:?}",
        p.display()
    );
}

#[test]
fn records_checkpoints_and_snapshots_carry_units_numbers_and_probe_positions() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let case = root().join("cases/tiny.toml");
    // Snapshots, an extra probe and measurement noise.
    let sets = [
        "--set",
        "output.snapshot_dt=1.0",
        "--set",
        "probes=[{name=\"floor\", x=1.0, y=-1.0}]",
        "--set",
        "control.noise.variance=1e-8",
        "--set",
        "control.noise.seed=7",
    ];
    let run = |extra: &[&str]| {
        let mut args = vec![
            "run",
            case.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(extra);
        args.extend(sets);
        cavity(&args)
    };
    let r = run(&["--steps", "40"]);
    assert!(r.status.success(), "{}", text(&r.stderr));
    let rec = out.join("probes.h5");
    no_dataset_without_units(&rec);
    {
        let f = hdf5::File::open(&rec).unwrap();
        let units = |d: &str| {
            cavity_control::h5io::dataset_units(&f, d).unwrap_or_else(|| panic!("{d}: no units"))
        };
        assert_eq!(units("time"), "D/a_inf");
        assert!(units("y").starts_with("rho_inf a_inf^2"));
        assert_eq!(units("y_clean"), units("y"));
        assert!(units("u").starts_with("a_inf^2/D"));
        // The sensor at the downstream wall's mid-depth, then the extra probe.
        let pos = f
            .dataset("probe_position")
            .unwrap()
            .read_2d::<f64>()
            .unwrap();
        assert_eq!(pos, ndarray::array![[2.0, -0.5], [1.0, -1.0]]);
        assert_eq!(units("probe_position"), "D");
        let names = cavity_control::h5io::read_str_attr(&f, "probe_names").unwrap();
        assert_eq!(names, "sensor,floor");
        assert_eq!(
            dtype(&f, "measurement_noise_seed"),
            TypeDescriptor::Unsigned(IntSize::U8)
        );
        assert_eq!(
            f.attr("measurement_noise_variance")
                .unwrap()
                .read_scalar::<f64>()
                .unwrap(),
            1e-8
        );
    }
    // The library's reader gives each signal's units back.
    let ts = cavity_control::TimeSeries::read(&rec).unwrap();
    assert_eq!(ts.units_of("time"), "D/a_inf");
    assert_eq!(ts.units_of("uw"), ts.units_of("u"));
    assert_eq!(
        ts.units_of("y_clean"),
        "not given",
        "not one of the signals read"
    );
    assert_eq!(ts.meta.measurement_noise_seed, Some(7));

    let ck = out.join("checkpoint.h5");
    no_dataset_without_units(&ck);
    {
        let f = hdf5::File::open(&ck).unwrap();
        assert_eq!(
            dtype(&f, "record_len"),
            TypeDescriptor::Unsigned(IntSize::U8)
        );
        assert_eq!(dtype(&f, "time"), TypeDescriptor::Float(FloatSize::U8));
    }
    let snaps: Vec<_> = std::fs::read_dir(out.join("snapshots"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "h5"))
        .collect();
    assert!(!snaps.is_empty());
    for s in &snaps {
        no_dataset_without_units(s);
    }

    // A restart from that checkpoint reads its numeric record_len.
    let r = run(&["--restart", ck.to_str().unwrap(), "--steps", "60"]);
    assert!(r.status.success(), "{}", text(&r.stderr));
    let ts = cavity_control::TimeSeries::read(&rec).unwrap();
    assert!(ts.len() > 8, "{} rows", ts.len());
}

#[test]
fn models_and_controllers_store_their_numbers_as_numbers_with_units_on_every_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("m.h5");
    let ctrl = dir.path().join("c.h5");
    let sys = cavity_control::StateSpace::new(
        ndarray::array![[1.5, -0.7], [1.0, 0.0]],
        ndarray::array![[1.0], [0.0]],
        ndarray::array![[0.5, 0.0]],
        ndarray::array![[0.0]],
        0.1,
    )
    .unwrap();
    common::write_model(
        &model,
        sys,
        cavity_control::model_io::ModelMeta {
            y_mean: Some(vec![0.7]),
            observer_order: Some(40),
            outputs: Some(vec![0]),
            ..Default::default()
        },
    );
    no_dataset_without_units(&model);
    let r = cavity(&[
        "design",
        model.to_str().unwrap(),
        "--qu",
        "1e-2",
        "--noise-var",
        "1e-4",
        "--process-var",
        "1e-3",
        "--qx-output",
        "2",
        "--out",
        ctrl.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", text(&r.stderr));
    no_dataset_without_units(&ctrl);
    let f = hdf5::File::open(&ctrl).unwrap();
    // y_offset is one number per sensor: a 1-D f64 array, as h5py reads it.
    let y = f.attr("y_offset").unwrap();
    assert_eq!(y.shape(), vec![1]);
    assert_eq!(y.read_raw::<f64>().unwrap(), vec![0.7]);
    for n in ["control_riccati_residual", "filter_riccati_residual", "qu"] {
        assert_eq!(dtype(&f, n), TypeDescriptor::Float(FloatSize::U8), "{n}");
    }
    let m = hdf5::File::open(&model).unwrap();
    assert_eq!(
        dtype(&m, "observer_order"),
        TypeDescriptor::Unsigned(IntSize::U8)
    );
}
