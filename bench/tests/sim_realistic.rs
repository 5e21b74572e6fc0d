//! The realistic scenario (`config/realistic.toml`: 16-bit encoders,
//! differenced rates, one-period actuation delay): AHC against CTC and TDE.

use omm_bench::simrun::{run, SimOptions, Tracking};
use omm_shared::scenario::{ControllerKind, RateSensing, Scenario};
use std::path::Path;

fn realistic() -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/realistic.toml");
    Scenario::from_toml_file(&path).unwrap()
}

fn sim(s: &Scenario, kind: ControllerKind) -> Tracking {
    run(
        s,
        &SimOptions {
            kind,
            duration_s: 30.0,
            learning_sign: -1.0,
            log_every: 1000,
        },
        |_| {},
    )
    .unwrap()
}

#[test]
fn the_realistic_scenario_is_what_its_name_says() {
    let s = realistic();
    assert_eq!(s.plant.sensors.arm_counts_per_rev, 65536);
    assert_eq!(s.plant.sensors.wheel_counts_per_rev, 65536);
    assert_eq!(s.plant.sensors.rate, RateSensing::Difference);
    assert_eq!(s.plant.actuators.delay_periods, 1);
    // Everything else is the paper's scenario.
    let mut p = Scenario::paper();
    p.name = s.name.clone();
    p.plant.sensors = s.plant.sensors;
    p.plant.actuators = s.plant.actuators;
    p.controller.rbf = s.controller.rbf;
    p.controller.tde = s.controller.tde;
    p.controller.ahc_tde = s.controller.ahc_tde;
    assert_eq!(p, s);
}

#[test]
fn ahc_beats_ctc_threefold_and_stays_within_2x_of_tde_on_realistic_sensors() {
    let s = realistic();
    let ctc = sim(&s, ControllerKind::Ctc);
    let tde = sim(&s, ControllerKind::Tde);
    let ahc = sim(&s, ControllerKind::Ahc);
    for i in 3..6 {
        let (a, c, t) = (
            ahc.rms_after_settle[i],
            ctc.rms_after_settle[i],
            tde.rms_after_settle[i],
        );
        assert!(a * 3.0 <= c, "θ{}: AHC rms {a} vs CTC rms {c}", i - 2);
        // TDE cancels the lumped disturbance one period late, which suits
        // this scenario's Coulomb switches better than an adaptive law can
        // (docs/controller.md): AHC is held to within 2× of it.
        assert!(a <= 2.0 * t, "θ{}: AHC rms {a} vs TDE rms {t}", i - 2);
    }
}

#[test]
fn the_paper_settings_of_ahc_degrade_on_realistic_sensors() {
    // Why the realistic scenario changes the network's filters: with the
    // paper's 30 Hz q̈ filter and unfiltered ė, θ1 is several times worse.
    let mut s = realistic();
    let tuned = sim(&s, ControllerKind::Ahc);
    s.controller.rbf = Scenario::paper().controller.rbf;
    let paper = sim(&s, ControllerKind::Ahc);
    assert!(
        paper.rms_after_settle[3] > 3.0 * tuned.rms_after_settle[3],
        "paper settings {:?} vs tuned {:?}",
        paper.rms_after_settle,
        tuned.rms_after_settle
    );
}
