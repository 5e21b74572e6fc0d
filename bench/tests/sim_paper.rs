//! Behaviour of the in-process simulation (Section IV and sanity cases).

use omm_bench::simrun::{run, SimOptions, Tracking};
use omm_shared::scenario::{
    ArmFriction, ControllerKind, CoulombScheme, Disturbance, ParamsSpec, Scenario, ServoModel,
};

fn sim(s: &Scenario, kind: ControllerKind, duration_s: f64, sign: f64) -> Tracking {
    run(
        s,
        &SimOptions {
            kind,
            duration_s,
            learning_sign: sign,
            log_every: 1000,
        },
        |_| {},
    )
    .unwrap()
}

#[test]
fn ahc_beats_ctc_at_least_fivefold_on_the_paper_scenario() {
    let s = Scenario::paper();
    let ctc = sim(&s, ControllerKind::Ctc, 30.0, -1.0);
    let ahc = sim(&s, ControllerKind::Ahc, 30.0, -1.0);
    for i in 3..6 {
        let (a, c) = (ahc.rms_after_settle[i], ctc.rms_after_settle[i]);
        assert!(a * 5.0 <= c, "θ{}: AHC rms {a} vs CTC rms {c}", i - 2);
    }
    // CTC really suffers from Δ2 + d2 (the reference run in `docs/controller.md`: 0.26 / 0.27 / 0.50 rad).
    assert!(ctc.rms_after_settle[3] > 0.1, "{ctc:?}");
    // And AHC does at least as well as the reference run (0.022 / 0.019 / 0.060 rad).
    for (i, r) in [(3, 0.022), (4, 0.019), (5, 0.060)] {
        assert!(
            ahc.rms_after_settle[i] < r,
            "θ{}: {} ≥ reference {r}",
            i - 2,
            ahc.rms_after_settle[i]
        );
    }
    assert_eq!(ahc.settle_s, 10.0);
    assert_eq!(ahc.samples, 20_001);
}

#[test]
fn the_printed_learning_sign_makes_tracking_worse() {
    // Guards against a sign regression in the learning law (eq. 30 as printed).
    let s = Scenario::paper();
    let right = sim(&s, ControllerKind::Ahc, 30.0, -1.0);
    let wrong = sim(&s, ControllerKind::Ahc, 30.0, 1.0);
    let ctc = sim(&s, ControllerKind::Ctc, 30.0, -1.0);
    assert!(
        wrong.rms_after_settle[3] > 10.0 * right.rms_after_settle[3],
        "{wrong:?} vs {right:?}"
    );
    assert!(
        wrong.rms_after_settle[3] > ctc.rms_after_settle[3],
        "printed sign is worse than plain CTC on θ1"
    );
}

#[test]
fn ctc_tracks_exactly_without_friction_disturbance_or_model_error() {
    let mut s = Scenario::paper();
    s.plant.params = ParamsSpec::Preset("nominal".into());
    s.plant.friction = ArmFriction::none();
    s.plant.disturbance = Disturbance::none();
    s.plant.servo = ServoModel::Ideal;
    // Start on the trajectory so the test is about tracking, not about the transient.
    let d = s.trajectory.eval(0.0);
    s.initial.q = d.q;
    s.initial.qd = d.qd;
    s.settle_s = 1.0;
    let ctc = sim(&s, ControllerKind::Ctc, 10.0, -1.0);
    for i in 3..6 {
        assert!(
            ctc.max_after_settle[i] < 1e-3,
            "θ{}: {:?}",
            i - 2,
            ctc.max_after_settle
        );
    }
    for i in 0..3 {
        assert!(
            ctc.max_after_settle[i] < 1e-3,
            "platform {i}: {:?}",
            ctc.max_after_settle
        );
    }
}

#[test]
fn platform_error_decays_as_e1_dot_equals_minus_kp1_e1() {
    // Ideal kinematic platform: ė1 = −kp1 e1 (eq. 11), so e1(t) = e1(0) exp(−kp1 t).
    let mut s = Scenario::paper();
    s.plant.servo = ServoModel::Ideal;
    let kp1 = 5.0;
    let mut rows = Vec::new();
    run(
        &s,
        &SimOptions {
            kind: ControllerKind::Ctc,
            duration_s: 1.0,
            learning_sign: -1.0,
            log_every: 1,
        },
        |r| rows.push(*r),
    )
    .unwrap();
    let e0 = rows[0].error;
    assert!(
        (e0[0] + 2.0).abs() < 1e-12 && (e0[1] - 6.0).abs() < 1e-12,
        "{e0:?}"
    );
    for r in rows.iter().step_by(50) {
        for i in 0..3 {
            let expect = e0[i] * (-kp1 * r.t).exp();
            // Zero-order hold at 1 kHz: exact per step is (1 − kp1·dt)^k.
            let tol = 5e-3 * e0[i].abs() + 1e-9;
            assert!(
                (r.error[i] - expect).abs() < tol,
                "t={} axis {i}: {} vs {expect}",
                r.t,
                r.error[i]
            );
        }
    }
}

/// The paper scenario with the given Coulomb scheme and RK4 steps per period.
fn integrated(coulomb: CoulombScheme, substeps: usize) -> Scenario {
    let mut s = Scenario::paper();
    s.plant.coulomb = coulomb;
    s.plant.substeps = substeps;
    s
}

#[test]
fn ahc_and_ctc_tracking_match_a_fine_integration() {
    // What the simulator reports (arm RMS after settling, 30 s of the paper
    // scenario) with the default integrator (one RK4 step per 1 ms period,
    // stick-slip events located) against 256 steps per period, for both
    // controllers. Measured (x86-64, this revision), relative to 256 steps:
    //   events × 1:     AHC 1.4e-3 / 1.7e-3 / 5.0e-4, CTC 1.7e-6 / 2.4e-6 / 1.7e-6
    //   fixed_step × 1: AHC 1.0e-1 / 5.6e-2 / 1.2e-1, CTC 4.0e-2 / 4.2e-2 / 3.9e-2
    //   events × 64:    AHC ≤ 1.6e-6, CTC ≤ 4e-11 (the reference has converged)
    // The tolerances leave about 3× (AHC, whose adaptive loop amplifies the
    // fourth-order error of smooth stretches) and 40× (CTC) of room for
    // other compilers and targets. The former default (one step, sgn(θ̇) at
    // every stage) is first order across each switch: more than 10× further
    // off than the event scheme on every joint.
    for (kind, tol) in [(ControllerKind::Ahc, 5e-3), (ControllerKind::Ctc, 1e-4)] {
        let def = Scenario::paper();
        assert_eq!(
            (def.plant.coulomb, def.plant.substeps),
            (CoulombScheme::Events, 1)
        );
        let rms = |s: &Scenario| sim(s, kind, 30.0, -1.0).rms_after_settle;
        let coarse = rms(&def);
        let fine = rms(&integrated(CoulombScheme::Events, 256));
        let mid = rms(&integrated(CoulombScheme::Events, 64));
        let fixed = rms(&integrated(CoulombScheme::FixedStep, 1));
        for i in 3..6 {
            let rel = |x: f64| (x / fine[i] - 1.0).abs();
            println!(
                "{kind:?} θ{}: 256 steps {:.6}; events × 1 {:.6} ({:.1e}); fixed_step × 1 {:.6} ({:.1e}); events × 64 ({:.1e})",
                i - 2,
                fine[i],
                coarse[i],
                rel(coarse[i]),
                fixed[i],
                rel(fixed[i]),
                rel(mid[i])
            );
            assert!(
                rel(mid[i]) < 1e-4,
                "{kind:?} θ{}: 64 steps {} vs 256 steps {}",
                i - 2,
                mid[i],
                fine[i]
            );
            assert!(
                rel(coarse[i]) < tol,
                "{kind:?} θ{}: events × 1 RMS {} vs {} (256 steps)",
                i - 2,
                coarse[i],
                fine[i]
            );
            assert!(
                rel(fixed[i]) > 10.0 * rel(coarse[i]),
                "{kind:?} θ{}: fixed_step × 1 RMS {} is not 10× further from {} than events × 1 ({})",
                i - 2,
                fixed[i],
                fine[i],
                coarse[i]
            );
        }
    }
}
