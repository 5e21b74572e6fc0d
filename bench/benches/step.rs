//! Compute cost of one controller step and of the model (criterion).
//!
//! `cargo bench -p omm-bench --bench step` — medians are what the README and
//! the issue notes quote. The state is taken from a running simulation so
//! the branch pattern is realistic.

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion};
use nalgebra::Vector6;
use omm_controller::{ArmLaw, LawConfig};
use omm_plant::{Actuation, SimPlant};
use omm_shared::abi::PlantState;
use omm_shared::scenario::{ControllerKind, Scenario};
use omm_shared::{Model, ModelData, RobotParams};

/// A law and a realistic mid-run state (after 12 s of the paper scenario).
fn setup(kind: ControllerKind, nodes: usize) -> (ArmLaw, PlantState) {
    let mut s = Scenario::paper();
    s.controller.rbf.nodes = nodes;
    let cfg = LawConfig::new(kind, &s.controller, &s.trajectory, s.period_s).unwrap();
    let mut law = ArmLaw::new(cfg).unwrap();
    let mut plant = SimPlant::new(&s.plant, &s.initial, s.period_s).unwrap();
    for _ in 0..12_000 {
        let st = plant.state();
        let cmd = law.update(&st, st.sim_time_ns as f64 * 1e-9);
        plant.step(&Actuation::from_command(&cmd));
    }
    (law, plant.state())
}

fn controller_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("controller_update");
    for kind in [ControllerKind::Ahc, ControllerKind::Ctc] {
        let (mut law, mut st) = setup(kind, 7);
        let mut t = st.sim_time_ns as f64 * 1e-9;
        g.bench_function(kind.name(), |b| {
            b.iter(|| {
                t += 1e-3;
                st.seq += 1;
                black_box(law.update(black_box(&st), t))
            })
        });
    }
    g.finish();
}

/// The AHC step with its desired state from the trajectory follower (a
/// 64-point message, spliced in, sampled each step) against the step with
/// the scenario's built-in sinusoid, in the same run.
fn reference_step(c: &mut Criterion) {
    use omm_controller::trajectory::{Follower, TrajLimits};
    use omm_shared::abi::Trajectory;
    let mut g = c.benchmark_group("ahc_step_reference");
    let (mut law, mut st) = setup(ControllerKind::Ahc, 7);
    let mut t = st.sim_time_ns as f64 * 1e-9;
    g.bench_function("sinusoid", |b| {
        b.iter(|| {
            t += 1e-3;
            st.seq += 1;
            black_box(law.update(black_box(&st), t))
        })
    });
    let (mut law, mut st) = setup(ControllerKind::Ahc, 7);
    let mut f = Follower::new(TrajLimits {
        position_min: [-100.0; 6],
        position_max: [100.0; 6],
        max_rate: [5.0; 6],
        max_jump: [0.05; 6],
    });
    let t0 = st.sim_time_ns;
    f.hold_at(&st.q, t0);
    let mut m = Trajectory::zeroed();
    m.seq = 1;
    m.start_time_ns = t0;
    m.n_points = 64;
    for k in 0..64 {
        // 64 points, 1 s apart: the bench stays inside the message.
        m.time_from_start_ns[k] = (k as u64 + 1) * 1_000_000_000;
        m.q[k] = st.q.map(|x| x + 0.3 * ((k as f64) * 0.4).sin());
    }
    f.offer(&m, t0).unwrap();
    f.advance(t0);
    let mut now = t0;
    g.bench_function("trajectory", |b| {
        b.iter(|| {
            now += 1_000_000;
            if now >= t0 + 63_000_000_000 {
                now = t0 + 1_000_000; // stay inside the message, off the hold
            }
            st.seq += 1;
            f.advance(now);
            let des = f.sample(now);
            black_box(law.update_with(black_box(&st), now as f64 * 1e-9, &des))
        })
    });
    g.finish();
}

fn rbf_scaling(c: &mut Criterion) {
    let mut g = c.benchmark_group("ahc_update_nodes");
    for nodes in [7usize, 25, 100, 400] {
        let (mut law, mut st) = setup(ControllerKind::Ahc, nodes);
        let mut t = st.sim_time_ns as f64 * 1e-9;
        g.bench_with_input(BenchmarkId::from_parameter(nodes), &nodes, |b, _| {
            b.iter(|| {
                t += 1e-3;
                st.seq += 1;
                black_box(law.update(black_box(&st), t))
            })
        });
    }
    g.finish();
}

fn model(c: &mut Criterion) {
    let m = Model::new(&RobotParams::nominal());
    let mut d = ModelData::new();
    let q = Vector6::new(2.0, 2.0, 0.5, 1.0, 1.0, 1.0);
    let qd = Vector6::new(0.3, -0.2, 0.1, 0.3, 0.2, 0.1);
    let mut g = c.benchmark_group("model");
    g.bench_function("compute_m_c_bias", |b| {
        b.iter(|| m.compute(black_box(&q), black_box(&qd), &mut d))
    });
    // What the simulator's integrator evaluates per RK4 stage.
    g.bench_function("arm_rows_newton_euler", |b| {
        b.iter(|| m.arm_rows_mut(black_box(&q), black_box(&qd), &mut d))
    });
    g.finish();
    let s = Scenario::paper();
    let mut plant = SimPlant::new(&s.plant, &s.initial, s.period_s).unwrap();
    c.bench_function("plant_step_1ms", |b| {
        b.iter(|| plant.step(black_box(&Actuation::SAFE)))
    });
}

criterion_group!(benches, controller_step, reference_step, rbf_scaling, model);
criterion_main!(benches);
