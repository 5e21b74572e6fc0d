//! `omm tune`: gain selection by simulation. A seeded random search over the
//! controller's gains within stated ranges ([`space`]), then a local search
//! around the best point, each candidate scored on the nominal plant and on
//! two perturbed copies of it ([`Perturb::corners`], ±30 % by default), with
//! the scenario's own sensor and actuator models. Candidates are simulated
//! on every core (rayon) in batches of a fixed size, so the result depends
//! on the seed and the budget only, not on the number of cores.
//!
//! Score (lower is better), over the copies `c` and the arm joints `j`:
//! `mean ln(rms e_cj) + w · mean ln(rms Δτ_cj)`, `w` the torque weight
//! (default 0.25: doubling the torque chatter must buy a 16 % smaller error).
//! A candidate that diverges, or whose gains have no solution of eq. (31),
//! scores +∞.

use crate::perturb::Perturb;
use crate::simrun::SimResult;
use crate::sweep::{run_jobs, set_path, Job};
use omm_shared::scenario::{ControllerKind, Scenario};
use std::fmt::Write as _;

/// One tuned quantity: a scenario field (`name[i]` for an array element)
/// searched on `[lo, hi]`, log-uniformly when `log`.
#[derive(Debug, Clone, Copy)]
pub struct Param {
    /// Dotted field path, e.g. `controller.tde.mbar[2]`.
    pub path: &'static str,
    /// Lower bound.
    pub lo: f64,
    /// Upper bound.
    pub hi: f64,
    /// Searched in `ln` space.
    pub log: bool,
}

const fn p(path: &'static str, lo: f64, hi: f64) -> Param {
    Param {
        path,
        lo,
        hi,
        log: true,
    }
}

/// The search space of each law (every range log-uniform). `M̄` stays below
/// twice the smallest arm inertia of the nominal model (0.18 / 0.18 / 0.037
/// kg·m²; `docs/controller.md`), where TDE's loop is stable.
pub fn space(kind: ControllerKind) -> Vec<Param> {
    let gains = [
        p("controller.kp2", 10.0, 400.0),
        p("controller.kd2", 4.0, 60.0),
    ];
    let tde = [
        p("controller.tde.mbar[0]", 0.005, 0.3),
        p("controller.tde.mbar[1]", 0.005, 0.3),
        p("controller.tde.mbar[2]", 0.001, 0.06),
        p("controller.tde.accel_filter_hz", 20.0, 500.0),
    ];
    let mut v = gains.to_vec();
    match kind {
        ControllerKind::Ctc => {}
        ControllerKind::Tde => v.extend(tde),
        ControllerKind::Ahc => v.extend([
            p("controller.rbf.gamma", 100.0, 2e4),
            p("controller.rbf.accel_filter_hz", 1.0, 100.0),
            p("controller.rbf.error_filter_hz", 20.0, 500.0),
        ]),
        ControllerKind::AhcTde => {
            v.extend(tde);
            v.extend([
                p("controller.ahc_tde.gamma", 1.0, 1e4),
                p("controller.ahc_tde.sigma_mod", 1e-3, 10.0),
                p("controller.ahc_tde.width", 0.3, 3.0),
            ]);
        }
    }
    v
}

/// Options of a tuning run.
#[derive(Debug, Clone, Copy)]
pub struct TuneOptions {
    /// The law tuned.
    pub kind: ControllerKind,
    /// Candidates evaluated (the starting point included); ≥ 2.
    pub budget: usize,
    /// Seed of the search.
    pub seed: u64,
    /// Simulated time per copy [s].
    pub duration_s: f64,
    /// Perturbation of the two copies (0.3 = ±30 %).
    pub perturb: f64,
    /// Weight `w` of the torque chatter in the score.
    pub torque_weight: f64,
}

/// One evaluated candidate.
#[derive(Debug, Clone)]
pub struct Evaluated {
    /// Parameter values, in [`space`] order.
    pub x: Vec<f64>,
    /// Score (+∞ if diverged or invalid).
    pub score: f64,
    /// Per copy: the run (None if invalid).
    pub runs: Vec<Option<SimResult>>,
}

impl Evaluated {
    /// Geometric means over copies and joints of the arm RMS error and Δτ RMS.
    pub fn means(&self) -> (f64, f64) {
        let (mut le, mut lt, mut n) = (0.0, 0.0, 0.0);
        for r in self.runs.iter().flatten() {
            for j in 0..3 {
                le += r.tracking.rms_after_settle[3 + j].ln();
                lt += r.torque.dtau_rms[j].ln();
                n += 1.0;
            }
        }
        ((le / n).exp(), (lt / n).exp())
    }
}

/// The result of [`tune`].
#[derive(Debug, Clone)]
pub struct TuneResult {
    /// The search space.
    pub space: Vec<Param>,
    /// The copies scored on.
    pub copies: Vec<Perturb>,
    /// Every candidate, in evaluation order (the first is the starting point).
    pub evaluated: Vec<Evaluated>,
    /// Index of the best candidate.
    pub best: usize,
    /// Sensitivity of the best point: per parameter, the scores at ×0.8 and ×1.25.
    pub sensitivity: Vec<(f64, f64)>,
    /// The scenario with the best point, as TOML.
    pub tuned: toml::Value,
}

/// splitmix64: a small, well-mixed, seedable generator.
#[derive(Debug, Clone)]
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform on [0, 1).
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Standard normal (Box–Muller).
    fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * core::f64::consts::PI * u2).cos()
    }
}

fn to_unit(p: &Param, v: f64) -> f64 {
    let v = v.clamp(p.lo, p.hi);
    if p.log {
        (v.ln() - p.lo.ln()) / (p.hi.ln() - p.lo.ln())
    } else {
        (v - p.lo) / (p.hi - p.lo)
    }
}

fn from_unit(p: &Param, u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    if p.log {
        (p.lo.ln() + u * (p.hi.ln() - p.lo.ln())).exp()
    } else {
        p.lo + u * (p.hi - p.lo)
    }
}

/// Splits `a.b[2]` into (`a.b`, Some(2)).
fn split_index(path: &str) -> (&str, Option<usize>) {
    match path.strip_suffix(']').and_then(|s| s.rsplit_once('[')) {
        Some((name, i)) => (name, i.parse().ok()),
        None => (path, None),
    }
}

fn get_path<'a>(root: &'a toml::Value, path: &str) -> Option<&'a toml::Value> {
    path.split('.').try_fold(root, |v, k| v.get(k))
}

/// Reads a parameter's value from a scenario value (a scalar gain, or an
/// array element); None if absent or not a number.
pub fn get_param(root: &toml::Value, path: &str) -> Option<f64> {
    let (name, idx) = split_index(path);
    let v = get_path(root, name)?;
    let v = match idx {
        Some(i) => v.as_array()?.get(i)?,
        None => v,
    };
    v.as_float().or_else(|| v.as_integer().map(|i| i as f64))
}

/// Sets a parameter (an array element keeps its siblings).
pub fn set_param(root: &mut toml::Value, path: &str, x: f64) -> Result<(), String> {
    let (name, idx) = split_index(path);
    match idx {
        None => set_path(root, name, &toml::Value::Float(x)),
        Some(i) => {
            let mut arr = get_path(root, name)
                .and_then(|v| v.as_array())
                .cloned()
                .ok_or_else(|| format!("{name}: not an array in the scenario"))?;
            if i >= arr.len() {
                return Err(format!("{path}: index out of range"));
            }
            arr[i] = toml::Value::Float(x);
            set_path(root, name, &toml::Value::Array(arr))
        }
    }
}

/// A scenario with every field written out (defaults included), so every
/// tuned field has a place.
pub fn canonical(s: &Scenario) -> Result<toml::Value, String> {
    toml::Value::try_from(s).map_err(|e| e.to_string())
}

fn score_of(runs: &[Option<SimResult>], w: f64) -> f64 {
    let (mut le, mut lt, mut n) = (0.0, 0.0, 0.0);
    for r in runs {
        let Some(r) = r.filter(SimResult::is_finite) else {
            return f64::INFINITY;
        };
        for j in 0..3 {
            le += r.tracking.rms_after_settle[3 + j].max(1e-12).ln();
            lt += r.torque.dtau_rms[j].max(1e-12).ln();
            n += 1.0;
        }
    }
    let s = (le + w * lt) / n;
    if s.is_finite() {
        s
    } else {
        f64::INFINITY
    }
}

/// Candidates per batch: fixed, so the search does not depend on the cores.
const BATCH: usize = 8;

/// Scores the candidates `xs` on every copy (all runs in parallel).
fn evaluate(
    base: &toml::Value,
    space: &[Param],
    copies: &[Perturb],
    xs: &[Vec<f64>],
    opts: &TuneOptions,
    done: &(dyn Fn() + Sync),
) -> Result<Vec<Evaluated>, String> {
    let mut jobs = Vec::new();
    let mut valid = Vec::new();
    for x in xs {
        let mut v = base.clone();
        for (p, val) in space.iter().zip(x) {
            set_param(&mut v, p.path, *val)?;
        }
        let text = toml::to_string(&v).map_err(|e| e.to_string())?;
        match Scenario::from_toml_str(&text, "candidate") {
            Ok(s) => {
                valid.push(true);
                for c in copies {
                    jobs.push(Job {
                        scenario: c.apply(&s)?,
                        kind: opts.kind,
                        duration_s: opts.duration_s,
                    });
                }
            }
            Err(_) => valid.push(false),
        }
    }
    let n_copies = copies.len();
    let results = run_jobs(&jobs, || {});
    let mut it = results.chunks(n_copies);
    let mut out = Vec::new();
    for (x, ok) in xs.iter().zip(valid) {
        let runs: Vec<Option<SimResult>> = if ok {
            it.next().map(<[_]>::to_vec).unwrap_or_default()
        } else {
            vec![None; n_copies]
        };
        out.push(Evaluated {
            x: x.clone(),
            score: score_of(&runs, opts.torque_weight),
            runs,
        });
        done();
    }
    Ok(out)
}

/// Runs the search from `start` (its values are the first candidate).
/// `progress(evaluated, best_score)` is called after every batch.
pub fn tune(
    start: &Scenario,
    opts: &TuneOptions,
    progress: &(dyn Fn(usize, f64) + Sync),
) -> Result<TuneResult, String> {
    if opts.budget < 2 {
        return Err(format!("budget = {} must be at least 2", opts.budget));
    }
    let base = canonical(start)?;
    let space = space(opts.kind);
    let [a, b] = Perturb::corners(opts.perturb);
    let copies = vec![Perturb::NONE, a, b];
    let x0: Vec<f64> = space
        .iter()
        .map(|p| get_param(&base, p.path).ok_or_else(|| format!("{}: not in the scenario", p.path)))
        .collect::<Result<_, _>>()?;
    let mut rng = Rng(opts.seed ^ 0x6F6D_6D5F_7475_6E65);
    let mut evaluated: Vec<Evaluated> = Vec::with_capacity(opts.budget);
    let explore = opts.budget / 2;
    let noop = || {};
    while evaluated.len() < opts.budget {
        let n = BATCH.min(opts.budget - evaluated.len());
        let best = evaluated
            .iter()
            .min_by(|a, b| a.score.total_cmp(&b.score))
            .map(|e| e.x.clone());
        let mut xs = Vec::with_capacity(n);
        for k in 0..n {
            let idx = evaluated.len() + k;
            let x: Vec<f64> = if idx == 0 {
                x0.clone()
            } else if idx < explore || best.is_none() {
                space.iter().map(|p| from_unit(p, rng.uniform())).collect()
            } else {
                // Local search: Gaussian steps in the unit box, shrinking.
                let frac = (idx - explore) as f64 / (opts.budget - explore).max(1) as f64;
                let r = 0.15 * (1.0 - frac) + 0.03 * frac;
                let b = best.as_ref().unwrap();
                space
                    .iter()
                    .zip(b)
                    .map(|(p, v)| from_unit(p, to_unit(p, *v) + r * rng.normal()))
                    .collect()
            };
            xs.push(x);
        }
        let batch = evaluate(&base, &space, &copies, &xs, opts, &noop)?;
        evaluated.extend(batch);
        let best = evaluated
            .iter()
            .map(|e| e.score)
            .fold(f64::INFINITY, f64::min);
        progress(evaluated.len(), best);
    }
    let best = evaluated
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.score.total_cmp(&b.1.score))
        .map(|(i, _)| i)
        .unwrap_or(0);
    // Sensitivity: one parameter at a time, ×0.8 and ×1.25.
    let bx = evaluated[best].x.clone();
    let mut xs = Vec::new();
    for i in 0..space.len() {
        for f in [0.8, 1.25] {
            let mut x = bx.clone();
            x[i] *= f;
            xs.push(x);
        }
    }
    let sens = evaluate(&base, &space, &copies, &xs, opts, &noop)?;
    let sensitivity = sens.chunks(2).map(|c| (c[0].score, c[1].score)).collect();
    let mut tuned = base.clone();
    for (p, v) in space.iter().zip(&bx) {
        set_param(&mut tuned, p.path, *v)?;
    }
    Ok(TuneResult {
        space,
        copies,
        evaluated,
        best,
        sensitivity,
        tuned,
    })
}

fn fmt_x(v: f64) -> String {
    format!("{v:.4}")
}

impl TuneResult {
    /// The best candidate.
    pub fn best(&self) -> &Evaluated {
        &self.evaluated[self.best]
    }

    /// The starting point.
    pub fn start(&self) -> &Evaluated {
        &self.evaluated[0]
    }

    /// The Markdown report: the best point, the error/Δτ trade-off (the
    /// Pareto front of every candidate), the sensitivity.
    pub fn report(&self, command: &str, scenario: &str, opts: &TuneOptions) -> String {
        let mut s = String::new();
        let best = self.best();
        writeln!(
            s,
            "# omm tune: {} on '{scenario}'\n\n`{command}`\n",
            opts.kind.name()
        )
        .unwrap();
        writeln!(
            s,
            "Budget {} candidates (the starting point included), seed {}, {} s simulated per copy, torque weight {}. \
             Score = mean over copies and arm joints of ln(rms e) + w·ln(rms Δτ); lower is better.\n",
            opts.budget, opts.seed, opts.duration_s, opts.torque_weight
        )
        .unwrap();
        writeln!(s, "Copies scored on:\n").unwrap();
        for c in &self.copies {
            writeln!(s, "* {}", c.label()).unwrap();
        }
        writeln!(
            s,
            "\n## Best point (score {:.4}; starting point {:.4})\n",
            best.score,
            self.start().score
        )
        .unwrap();
        writeln!(s, "| parameter | range | start | best |\n|---|---|---|---|").unwrap();
        for (i, p) in self.space.iter().enumerate() {
            writeln!(
                s,
                "| `{}` | {}..{}{} | {} | {} |",
                p.path,
                p.lo,
                p.hi,
                if p.log { " (log)" } else { "" },
                fmt_x(self.start().x[i]),
                fmt_x(best.x[i])
            )
            .unwrap();
        }
        writeln!(
            s,
            "\n| copy | θ1 rms | θ2 rms | θ3 rms | Δτ1 rms | Δτ2 rms | Δτ3 rms |\n|---|---|---|---|---|---|---|"
        )
        .unwrap();
        for (c, r) in self.copies.iter().zip(&best.runs) {
            match r {
                Some(r) => {
                    write!(s, "| {} |", c.label()).unwrap();
                    for v in r.tracking.rms_after_settle[3..6]
                        .iter()
                        .chain(&r.torque.dtau_rms)
                    {
                        write!(s, " {v:.3e} |").unwrap();
                    }
                    s.push('\n');
                }
                None => writeln!(s, "| {} | invalid |||||", c.label()).unwrap(),
            }
        }
        // Pareto front of (error, Δτ) geometric means.
        let mut pts: Vec<(f64, f64, usize)> = self
            .evaluated
            .iter()
            .enumerate()
            .filter(|(_, e)| e.score.is_finite())
            .map(|(i, e)| {
                let (a, b) = e.means();
                (a, b, i)
            })
            .collect();
        pts.sort_by(|a, b| a.1.total_cmp(&b.1));
        let mut front = Vec::new();
        let mut best_err = f64::INFINITY;
        for p in pts {
            if p.0 < best_err {
                best_err = p.0;
                front.push(p);
            }
        }
        writeln!(
            s,
            "\n## Trade-off: arm error against torque chatter\n\nThe candidates no other beats on both (geometric means over copies and joints), by increasing Δτ:\n\n| candidate | rms e [rad] | rms Δτ [N·m] | score |\n|---|---|---|---|"
        )
        .unwrap();
        for (e, t, i) in front.iter().take(12) {
            writeln!(
                s,
                "| {i}{} | {e:.3e} | {t:.3e} | {:.4} |",
                if *i == self.best { " (best)" } else { "" },
                self.evaluated[*i].score
            )
            .unwrap();
        }
        writeln!(
            s,
            "\n## Sensitivity of the best point\n\nScore with one parameter scaled, the others at the best point (best {:.4}):\n\n| parameter | ×0.8 | ×1.25 |\n|---|---|---|",
            best.score
        )
        .unwrap();
        for (p, (lo, hi)) in self.space.iter().zip(&self.sensitivity) {
            writeln!(s, "| `{}` | {lo:.4} | {hi:.4} |", p.path).unwrap();
        }
        let diverged = self
            .evaluated
            .iter()
            .filter(|e| !e.score.is_finite())
            .count();
        writeln!(
            s,
            "\n{diverged} of {} candidates diverged or were refused (score +∞).",
            self.evaluated.len()
        )
        .unwrap();
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameters_are_read_and_written_in_place() {
        let mut v = canonical(&Scenario::paper()).unwrap();
        assert_eq!(get_param(&v, "controller.kp2"), Some(19.0));
        assert_eq!(get_param(&v, "controller.tde.mbar[2]"), Some(0.01));
        set_param(&mut v, "controller.tde.mbar[2]", 0.02).unwrap();
        set_param(&mut v, "controller.kp2", 30.0).unwrap();
        let s: Scenario = v.try_into().unwrap();
        assert_eq!(s.controller.tde.mbar, [0.05, 0.05, 0.02]);
        assert_eq!(
            s.controller.kp2,
            omm_shared::scenario::GainSpec::Scalar(30.0)
        );
        for k in ControllerKind::ALL {
            let base = canonical(&Scenario::paper()).unwrap();
            for p in space(k) {
                assert!(get_param(&base, p.path).is_some(), "{}", p.path);
                let u = to_unit(&p, from_unit(&p, 0.3));
                assert!((u - 0.3).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn the_generator_is_seeded() {
        let (mut a, mut b, mut c) = (Rng(1), Rng(1), Rng(2));
        let va: Vec<u64> = (0..4).map(|_| a.next_u64()).collect();
        let vb: Vec<u64> = (0..4).map(|_| b.next_u64()).collect();
        let vc: Vec<u64> = (0..4).map(|_| c.next_u64()).collect();
        assert_eq!(va, vb);
        assert_ne!(va, vc);
        assert!((0..1000).all(|_| (0.0..1.0).contains(&a.uniform())));
    }
}
