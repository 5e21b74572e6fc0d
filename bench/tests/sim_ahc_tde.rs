//! AHC-TDE (`--controller ahc-tde`): TDE as the nominal part and an RBF
//! network, reading the desired trajectory, learning what TDE gets wrong.
//! What makes it different, in closed loop with the simulated robot: with
//! learning rate 0 it is TDE exactly; its desired-input network stays
//! bounded over 100 s; the controller `config/realistic.toml` ships
//! transfers to a plant it was not tuned on.

use omm_bench::perturb::Perturb;
use omm_bench::simrun::{run_full, SimOptions, SimResult};
use omm_shared::scenario::{ControllerKind, Scenario};
use std::path::Path;

fn realistic() -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/realistic.toml");
    Scenario::from_toml_file(&path).unwrap()
}

fn sim(s: &Scenario, kind: ControllerKind, duration_s: f64, w: &mut Vec<(f64, f64)>) -> SimResult {
    run_full(
        s,
        &SimOptions {
            kind,
            duration_s,
            learning_sign: -1.0,
            log_every: 100,
        },
        |r| w.push((r.t, r.w_norm)),
    )
    .unwrap()
}

#[test]
fn with_learning_rate_zero_ahc_tde_is_tde_in_closed_loop() {
    let mut s = realistic();
    s.controller.ahc_tde.gamma = 0.0;
    let tde = sim(&s, ControllerKind::Tde, 15.0, &mut Vec::new());
    let mut w = Vec::new();
    let both = sim(&s, ControllerKind::AhcTde, 15.0, &mut w);
    assert_eq!(tde.tracking, both.tracking);
    assert_eq!(tde.torque, both.torque);
    assert!(w.iter().all(|(_, n)| *n == 0.0));
    // And with the shipped learning rate it is a different controller.
    let learned = sim(&realistic(), ControllerKind::AhcTde, 15.0, &mut Vec::new());
    assert_ne!(learned.tracking, tde.tracking);
    assert!(learned.max_w_norm > 0.0);
}

#[test]
fn the_desired_input_network_stays_bounded_over_100_s() {
    for s in [Scenario::paper(), realistic()] {
        let mut s = s;
        // The scenario's own ahc-tde network (desired input by default).
        assert_eq!(
            s.controller.ahc_tde.input,
            omm_shared::scenario::RbfInput::Desired
        );
        s.settle_s = 10.0;
        let mut w = Vec::new();
        let r = sim(&s, ControllerKind::AhcTde, 100.0, &mut w);
        assert!(r.is_finite(), "{}: {r:?}", s.name);
        let max_in = |a: f64, b: f64| {
            w.iter()
                .filter(|(t, _)| *t >= a && *t < b)
                .map(|(_, n)| *n)
                .fold(0.0f64, f64::max)
        };
        let (early, late) = (max_in(0.0, 50.0), max_in(50.0, 100.1));
        assert!(early > 0.0, "{}: the network never learned", s.name);
        // Bounded: the second half's weights no larger than 1.5× the first half's.
        assert!(
            late <= 1.5 * early,
            "{}: ‖Ŵ‖ max {early} over 0–50 s, {late} over 50–100 s",
            s.name
        );
        for j in 3..6 {
            assert!(
                r.tracking.rms_after_settle[j] < 0.05,
                "{}: θ{} rms {}",
                s.name,
                j - 2,
                r.tracking.rms_after_settle[j]
            );
        }
    }
}

#[test]
fn the_shipped_controller_transfers_to_a_perturbed_plant() {
    // config/realistic.toml's AHC-TDE on plants it was not set up on:
    // ±30 % masses and inertias, ±30 % friction, the disturbance at another
    // frequency. (Lighter links with less friction, params and friction
    // both ×0.7, are outside: AHC-TDE and the tuned TDE both lose several
    // times there, docs/controller.md.)
    let s = realistic();
    let own = sim(&s, ControllerKind::AhcTde, 30.0, &mut Vec::new());
    for p in [
        Perturb {
            params: 1.3,
            friction: 1.3,
            disturbance: 1.0,
            disturbance_omega: 1.3,
        },
        Perturb {
            params: 1.3,
            friction: 0.7,
            disturbance: 1.0,
            disturbance_omega: 1.3,
        },
        Perturb {
            params: 0.7,
            friction: 1.3,
            disturbance: 1.0,
            disturbance_omega: 0.7,
        },
    ] {
        let other = sim(
            &p.apply(&s).unwrap(),
            ControllerKind::AhcTde,
            30.0,
            &mut Vec::new(),
        );
        for j in 3..6 {
            let (a, b) = (
                own.tracking.rms_after_settle[j],
                other.tracking.rms_after_settle[j],
            );
            assert!(
                b <= 1.5 * a && a <= 1.5 * b,
                "{}: θ{} rms {a} on its own plant, {b} on the perturbed one",
                p.label(),
                j - 2
            );
        }
    }
}
