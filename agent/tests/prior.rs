//! A network trained on the kinematic prior is fed it: the forecaster sees from the model's
//! input shape that it reads the prior, and adds mate-track's planes to the History. The
//! fixture (models/make_prior_probe.py) turns each prior plane into the "allo" logit
//! 20 · (p − 1/2) and nothing else, so its forecast follows from the prior alone.

use mate_agent::Forecaster;
use mate_agent::forecaster::ForecastShape;
use mate_track::{Kinematic, prior};
use mate_wire::history::{History, input_channels};
use mate_wire::{BevGrid, Class, Pose2};
use std::path::PathBuf;

#[test]
fn a_model_that_reads_the_prior_is_given_mate_tracks_planes() {
    let fixture = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/prior-probe.onnx");
    let shape = ForecastShape::shipped();
    let forecaster = Forecaster::load(&fixture, shape).expect("the probe loads");
    assert!(forecaster.reads_prior());
    let shipped = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/forecaster.onnx");
    if let Ok(f) = Forecaster::load(&shipped, shape) {
        assert!(
            !f.reads_prior(),
            "the shipped model reads the History alone"
        );
    }

    // A car's near face 11 m to the right, crossing at 8 m/s, seen for five frames.
    let grid = BevGrid::default();
    let mut h = History::new(grid, shape.t_past, 4.5, 1.8);
    for k in 0..shape.t_past {
        let mut hits = vec![0u8; grid.cells()];
        let y = -14.0 + 4.0 * k as f64;
        grid.fill_box(&Pose2::new(11.35, y, 0.0), 0.5, 4.5, 1, &mut hits);
        h.push(Pose2::default(), &hits);
    }
    let mut input = vec![0f32; input_channels(shape.t_past) * grid.cells()];
    h.write_input(&mut input);
    assert_eq!(
        forecaster.input_len(),
        input.len(),
        "callers give the History alone"
    );

    let forecast = forecaster.predict(&input).unwrap();
    let mut planes = vec![0f32; prior::CHANNELS * grid.cells()];
    let k = Kinematic::new(grid, shape.t_past, shape.frame_dt);
    prior::floats(&k, &input, &mut planes).unwrap();
    assert!(planes.iter().any(|&p| p > 0.9), "the car is in the prior");
    for t in 0..shape.t_future {
        let allo = forecast.plane(t, Class::Allo);
        for (i, &got) in allo.iter().enumerate() {
            let a = (20.0 * (planes[t * grid.cells() + i] - 0.5)).exp();
            let want = a / (2.0 + a);
            assert!(
                (got - want).abs() < 1e-4,
                "t {t} cell {i}: {got} against {want}"
            );
        }
    }
}
