//! `navtwin run … --rrd FILE`: a CI-size fixed mock-up run is recorded, the .rrd decoded
//! with Rerun's own decoder (as viz/tests/rrd_roundtrip.rs does) holds the cameras, tracker
//! frames, pivot calibration and the 36 fiducials where the model has them; the run's
//! outputs are byte-identical with and without the recording.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::expect_used)]

use navtwin_lab::calibrated_tracker::mockup_fiducials_m;
use navtwin_lab::placement::{Mount, w_t_m};
use navtwin_scenarios::{RunOptions, Size, run_scenario_recorded};
use navtwin_viz::VizOptions;
use navtwin_viz::readback::{self, batches, has_data};
use rerun::components::{Position3D, Resolution, Scalar, Translation3D};
use rerun::log::Chunk;
use std::path::Path;

/// All data chunks of the recording (not the blueprint) in an .rrd file.
fn read_chunks(path: &Path) -> Vec<Chunk> {
    readback::read_chunks(path).expect("a readable .rrd")
}

fn run(out: &Path, viz: &VizOptions) {
    run_scenario_recorded(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("fixed_mockup.toml"),
        &RunOptions {
            out: Some(out.to_owned()),
            size: Size::Ci,
            ..RunOptions::default()
        },
        viz,
    )
    .expect("fixed_mockup at CI size runs");
}

#[test]
fn a_recorded_run_holds_cameras_frames_and_fiducials_and_the_same_outputs() {
    let tmp = tempfile::tempdir().unwrap();
    let rrd = tmp.path().join("run.rrd");
    run(&tmp.path().join("plain"), &VizOptions::default());
    run(&tmp.path().join("recorded"), &VizOptions::save(&rrd));
    for f in ["summary.json", "trials.csv"] {
        assert_eq!(
            std::fs::read(tmp.path().join("plain").join(f)).unwrap(),
            std::fs::read(tmp.path().join("recorded").join(f)).unwrap(),
            "{f} differs with a recording"
        );
    }

    let chunks = read_chunks(&rrd);
    for entity in [
        "world/cameras/cam0/image",
        "world/cameras/cam1/image",
        "world/cameras/cam2/image",
        "world/tracker",
        "world/tracker/bodies/Stylus",
        "world/tracker/pointer_calibration/poses",
        "world/tracker/pointer_calibration/pivot",
        "world/mockup/mesh",
        "world/mockup/fiducials/registration",
        "series/fixed/fre36_mm",
    ] {
        assert!(has_data(&chunks, entity), "no data at {entity}");
    }

    // The V100:R2's 640 × 480 sensor, once per camera.
    let res: Vec<Vec<Resolution>> = batches(
        &chunks,
        "world/cameras/cam0/image",
        rerun::Pinhole::descriptor_resolution(),
    );
    assert_eq!(res.len(), 1);
    assert_eq!((res[0][0].0.x(), res[0][0].0.y()), (640.0, 480.0));

    // The 36 fiducials in M where the model has them (f32: 1 µm at 200 mm), M placed at
    // W_T_M of the fixed mount; F0 at (5, 5, 19) mm in M.
    let model = mockup_fiducials_m();
    let fid: Vec<Vec<Position3D>> = batches(
        &chunks,
        "world/mockup/fiducials/registration",
        rerun::Points3D::descriptor_positions(),
    );
    assert_eq!(fid.len(), 1);
    assert_eq!(fid[0].len(), 36);
    for (logged, m) in fid[0].iter().zip(&model) {
        for k in 0..3 {
            assert!(
                (f64::from(logged.0.0[k]) - m[k]).abs() < 1e-3,
                "{logged:?} vs {m}"
            );
        }
    }
    let f0 = fid[0][0].0.0;
    assert_eq!(f0, [5.0, 5.0, 19.0]);
    let place: Vec<Vec<Translation3D>> = batches(
        &chunks,
        "world/mockup",
        rerun::Transform3D::descriptor_translation(),
    );
    let w_t_m = w_t_m(Mount::Fixed);
    let t = place.last().expect("W_T_M logged")[0].0.0;
    for (logged, expected) in t.iter().zip(w_t_m.iso.translation.vector.iter()) {
        assert!((f64::from(*logged) - expected).abs() < 1e-3);
    }

    // Decimated tracker frames: some, not all (CI size: 36 fiducials × 10 frames + pivot).
    let stylus: Vec<Vec<Translation3D>> = batches(
        &chunks,
        "world/tracker/bodies/Stylus",
        rerun::Transform3D::descriptor_translation(),
    );
    assert!(!stylus.is_empty(), "no tracker frame logged");
    let fre: Vec<Vec<Scalar>> = batches(
        &chunks,
        "series/fixed/fre36_mm",
        rerun::Scalars::descriptor_scalars(),
    );
    assert_eq!(fre.len(), 1, "one FRE36 value per try (CI: one try)");
    assert!(fre[0][0].0.0 > 0.0 && fre[0][0].0.0 < 2.0);
}
