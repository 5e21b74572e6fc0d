//! Perturbed copies of a scenario's plant: the robots `omm tune` scores a
//! controller on, and the unseen plants of the transfer test and the goal
//! sweep. Only the simulated robot changes; the controller (its nominal
//! model, its gains) does not know.

use omm_shared::scenario::{ParamsSpec, Scenario};
use serde::{Deserialize, Serialize};

/// Factors applied to the plant (1 = unchanged). In a sweep row:
/// `perturb = { params = 1.3, friction = 0.7, disturbance = 1.3, disturbance_omega = 2.0 }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Perturb {
    /// Every mass and inertia of the platform and the three links (default 1); 0.1..=10.
    #[serde(default = "one")]
    pub params: f64,
    /// The arm friction `Δ2` (its overall scale and viscous term; default 1); 0..=10.
    #[serde(default = "one")]
    pub friction: f64,
    /// The disturbance amplitude (default 1); 0..=10.
    #[serde(default = "one")]
    pub disturbance: f64,
    /// The disturbance frequency (default 1); 0..=100.
    #[serde(default = "one")]
    pub disturbance_omega: f64,
}

fn one() -> f64 {
    1.0
}

impl Default for Perturb {
    fn default() -> Self {
        Self::NONE
    }
}

impl Perturb {
    /// No change.
    pub const NONE: Self = Self {
        params: 1.0,
        friction: 1.0,
        disturbance: 1.0,
        disturbance_omega: 1.0,
    };

    /// The two corners `omm tune` scores on besides the nominal plant:
    /// heavier links with less friction and a stronger, slower disturbance,
    /// and lighter links with more friction and a weaker, faster one (each
    /// by `f`, e.g. 0.3 for ±30 %).
    pub fn corners(f: f64) -> [Self; 2] {
        [
            Self {
                params: 1.0 + f,
                friction: 1.0 - f,
                disturbance: 1.0 + f,
                disturbance_omega: 1.0 - f,
            },
            Self {
                params: 1.0 - f,
                friction: 1.0 + f,
                disturbance: 1.0 - f,
                disturbance_omega: 1.0 + f,
            },
        ]
    }

    /// A short label, e.g. `params ×1.30, friction ×0.70`.
    pub fn label(&self) -> String {
        let mut parts = Vec::new();
        for (n, v) in [
            ("params", self.params),
            ("friction", self.friction),
            ("disturbance", self.disturbance),
            ("disturbance ω", self.disturbance_omega),
        ] {
            if v != 1.0 {
                parts.push(format!("{n} ×{v:.2}"));
            }
        }
        if parts.is_empty() {
            "nominal plant".into()
        } else {
            parts.join(", ")
        }
    }

    /// `s` with its plant perturbed; checks the factors' ranges.
    pub fn apply(&self, s: &Scenario) -> Result<Scenario, String> {
        for (n, v, lo, hi) in [
            ("perturb.params", self.params, 0.1, 10.0),
            ("perturb.friction", self.friction, 0.0, 10.0),
            ("perturb.disturbance", self.disturbance, 0.0, 10.0),
            (
                "perturb.disturbance_omega",
                self.disturbance_omega,
                0.0,
                100.0,
            ),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(format!("{n} = {v} must be in [{lo}, {hi}]"));
            }
        }
        let mut out = s.clone();
        if self.params != 1.0 {
            let mut p = s
                .plant
                .params
                .resolve("plant.params")
                .map_err(|e| e.to_string())?;
            let k = self.params;
            p.platform.mass *= k;
            p.platform.inertia *= k;
            for l in [&mut p.link1, &mut p.link2, &mut p.link3] {
                l.mass *= k;
                l.inertia *= k;
            }
            out.plant.params = ParamsSpec::Table(Box::new(p));
        }
        out.plant.friction.scale *= self.friction;
        for v in out.plant.friction.viscous.iter_mut() {
            *v *= self.friction;
        }
        for a in out.plant.disturbance.amplitude.iter_mut() {
            *a *= self.disturbance;
        }
        out.plant.disturbance.omega *= self.disturbance_omega;
        out.validate().map_err(|e| e.to_string())?;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perturbation_scales_the_plant_only() {
        let s = Scenario::paper();
        let p = Perturb {
            params: 1.3,
            friction: 0.7,
            disturbance: 1.5,
            disturbance_omega: 2.0,
        }
        .apply(&s)
        .unwrap();
        let a = s.plant.params.resolve("").unwrap();
        let b = p.plant.params.resolve("").unwrap();
        assert!((b.link2.mass - 1.3 * a.link2.mass).abs() < 1e-12);
        assert!((b.link3.inertia - 1.3 * a.link3.inertia).abs() < 1e-12);
        assert_eq!(b.link1.length, a.link1.length);
        assert!((p.plant.friction.scale - 3.5).abs() < 1e-12);
        assert!((p.plant.disturbance.amplitude[0] - 4.5).abs() < 1e-12);
        assert!((p.plant.disturbance.omega - 2.0).abs() < 1e-12);
        assert_eq!(p.controller, s.controller);
        assert_eq!(Perturb::NONE.apply(&s).unwrap(), s);
        assert!(Perturb {
            params: 0.0,
            ..Perturb::NONE
        }
        .apply(&s)
        .is_err());
    }
}
