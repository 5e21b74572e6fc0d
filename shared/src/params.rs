//! Robot parameters (TABLE I of the paper), loadable from TOML and validated at load.
//!
//! `RobotParams::default()` is the paper's nominal set (TABLE I "NV", the
//! controller's model); [`RobotParams::actual`] is TABLE I "AV" (the simulated
//! robot). Inertias are given as TABLE I gives them: the platform's about its
//! centre C, each link's about its *proximal joint* (`m l²/3` for a uniform
//! rod). The model derives the centre-of-mass inertia of a link by the
//! parallel-axis theorem, `I_com = I_joint − m (l/2)²` (= `m l²/12` for a rod).

use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;

/// The mobile platform: a uniform disk centred at C.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlatformParams {
    /// Mass `m0` [kg] (NV 60, AV 100); finite, > 0.
    pub mass: f64,
    /// Radius `ρ` [m] (0.32); finite, > 0.
    pub radius: f64,
    /// Moment of inertia about the vertical axis through C [kg·m²] (NV 3.072,
    /// AV 5.12 = `m ρ²/2`); finite, > 0.
    pub inertia: f64,
}

/// One arm link: a uniform rod, centre of mass at `l/2`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkParams {
    /// Mass [kg]; finite, > 0.
    pub mass: f64,
    /// Length [m] (joint to joint); finite, > 0.
    pub length: f64,
    /// Moment of inertia about the proximal joint axis [kg·m²] as in TABLE I
    /// (`m l²/3` for a uniform rod); finite and > `m l²/4` so that the
    /// centre-of-mass inertia is positive.
    pub inertia: f64,
}

impl LinkParams {
    /// Inertia about the link's centre of mass [kg·m²] (parallel-axis theorem).
    pub fn inertia_com(&self) -> f64 {
        self.inertia - self.mass * 0.25 * self.length * self.length
    }
}

/// The three identical offset castor wheels (Fig. 2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WheelParams {
    /// Wheel radius `r` [m] (0.1); finite, > 0.
    pub r: f64,
    /// Castor offset `d` between the steering axis F_i and the wheel centre O_i [m] (0.05); finite, > 0.
    pub d: f64,
    /// Distance `D` from C to each steering axis F_i [m] (0.2); finite, > 0, with `d/D ≤ 1/2` (Property 1).
    #[serde(rename = "D")]
    pub big_d: f64,
}

/// All parameters of the mobile manipulator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotParams {
    /// The platform.
    pub platform: PlatformParams,
    /// Link 1 (shoulder).
    pub link1: LinkParams,
    /// Link 2.
    pub link2: LinkParams,
    /// Link 3.
    pub link3: LinkParams,
    /// The castor wheels.
    pub wheels: WheelParams,
    /// Position of the arm's first joint in the platform frame `[x_b, y_b]` [m]
    /// (default `[0, 0]`, the centre C); finite, within the platform radius.
    #[serde(default)]
    pub mount: [f64; 2],
}

impl Default for RobotParams {
    /// TABLE I nominal values (NV), `r = 0.1`, `d = 0.05`, `D = 0.2` m, arm at C.
    fn default() -> Self {
        Self::nominal()
    }
}

impl RobotParams {
    /// TABLE I nominal values (NV): the controller's model.
    pub const fn nominal() -> Self {
        Self {
            platform: PlatformParams {
                mass: 60.0,
                radius: 0.32,
                inertia: 3.0720,
            },
            link1: LinkParams {
                mass: 5.0,
                length: 0.25,
                inertia: 0.1042,
            },
            link2: LinkParams {
                mass: 3.0,
                length: 0.35,
                inertia: 0.1225,
            },
            link3: LinkParams {
                mass: 2.0,
                length: 0.21,
                inertia: 0.0294,
            },
            wheels: WheelParams {
                r: 0.1,
                d: 0.05,
                big_d: 0.2,
            },
            mount: [0.0, 0.0],
        }
    }

    /// TABLE I actual values (AV): the simulated robot.
    pub const fn actual() -> Self {
        Self {
            platform: PlatformParams {
                mass: 100.0,
                radius: 0.32,
                inertia: 5.1200,
            },
            link1: LinkParams {
                mass: 5.5,
                length: 0.25,
                inertia: 0.1146,
            },
            link2: LinkParams {
                mass: 3.5,
                length: 0.35,
                inertia: 0.1429,
            },
            link3: LinkParams {
                mass: 2.5,
                length: 0.21,
                inertia: 0.0367,
            },
            wheels: WheelParams {
                r: 0.1,
                d: 0.05,
                big_d: 0.2,
            },
            mount: [0.0, 0.0],
        }
    }

    /// The links in order.
    pub fn links(&self) -> [LinkParams; 3] {
        [self.link1, self.link2, self.link3]
    }

    /// A preset by name: `nominal` (NV) or `actual` (AV).
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "nominal" | "nv" | "NV" => Some(Self::nominal()),
            "actual" | "av" | "AV" => Some(Self::actual()),
            _ => None,
        }
    }

    /// Parses and validates parameters from TOML text; `origin` names the
    /// source in error messages (a file name, or `<string>`).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ParamsError> {
        let p: Self = toml::from_str(text).map_err(|e| ParamsError::Parse {
            origin: origin.to_string(),
            message: e.to_string(),
        })?;
        p.validate().map_err(|e| e.with_origin(origin))?;
        Ok(p)
    }

    /// Loads and validates parameters from a TOML file.
    pub fn from_toml_file(path: &Path) -> Result<Self, ParamsError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ParamsError::Io {
            origin: origin.clone(),
            message: e.to_string(),
        })?;
        Self::from_toml_str(&text, &origin)
    }

    /// Checks every field against its valid range; the error names the field.
    pub fn validate(&self) -> Result<(), ParamsError> {
        fn positive(field: &str, v: f64, unit: &str) -> Result<(), ParamsError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ParamsError::invalid(
                    field,
                    v,
                    format!("must be finite and > 0 [{unit}]"),
                ))
            }
        }
        let p = &self.platform;
        positive("platform.mass", p.mass, "kg")?;
        positive("platform.radius", p.radius, "m")?;
        positive("platform.inertia", p.inertia, "kg·m²")?;
        for (name, l) in [
            ("link1", &self.link1),
            ("link2", &self.link2),
            ("link3", &self.link3),
        ] {
            positive(&format!("{name}.mass"), l.mass, "kg")?;
            positive(&format!("{name}.length"), l.length, "m")?;
            positive(&format!("{name}.inertia"), l.inertia, "kg·m²")?;
            let min = l.mass * l.length * l.length / 4.0;
            if l.inertia <= min {
                return Err(ParamsError::invalid(
                    &format!("{name}.inertia"),
                    l.inertia,
                    format!(
                        "is the inertia about the proximal joint and must exceed m·l²/4 = {min:.6} kg·m² (uniform rod: m·l²/3 = {:.6})",
                        l.mass * l.length * l.length / 3.0
                    ),
                ));
            }
        }
        let w = &self.wheels;
        positive("wheels.r", w.r, "m")?;
        positive("wheels.d", w.d, "m")?;
        positive("wheels.D", w.big_d, "m")?;
        if w.d / w.big_d > 0.5 {
            return Err(ParamsError::invalid(
                "wheels.d",
                w.d,
                format!(
                    "gives d/D = {:.4}; Property 1 (rank J0 = 3) needs d/D ≤ 0.5, i.e. d ≤ {:.4} m",
                    w.d / w.big_d,
                    0.5 * w.big_d
                ),
            ));
        }
        for (i, v) in self.mount.iter().enumerate() {
            if !v.is_finite() {
                return Err(ParamsError::invalid(
                    &format!("mount[{i}]"),
                    *v,
                    "must be finite [m]".to_string(),
                ));
            }
        }
        let r = (self.mount[0].powi(2) + self.mount[1].powi(2)).sqrt();
        if r > p.radius {
            return Err(ParamsError::invalid(
                "mount",
                r,
                format!(
                    "(distance from C) must be ≤ platform.radius = {} m",
                    p.radius
                ),
            ));
        }
        Ok(())
    }
}

/// Why parameters could not be loaded.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamsError {
    /// The file could not be read.
    Io {
        /// File name.
        origin: String,
        /// OS error text.
        message: String,
    },
    /// The TOML did not parse or had unknown / missing fields.
    Parse {
        /// File name.
        origin: String,
        /// Parser message (names the key and line).
        message: String,
    },
    /// A field is outside its valid range.
    Invalid {
        /// File name, empty when validated in code.
        origin: String,
        /// Dotted field path, e.g. `link2.mass`.
        field: String,
        /// The offending value.
        value: f64,
        /// The valid range.
        expected: String,
    },
}

impl ParamsError {
    fn invalid(field: &str, value: f64, expected: String) -> Self {
        Self::Invalid {
            origin: String::new(),
            field: field.to_string(),
            value,
            expected,
        }
    }

    /// The same error, attributed to `origin`.
    pub fn with_origin(self, origin: &str) -> Self {
        match self {
            Self::Invalid {
                field,
                value,
                expected,
                ..
            } => Self::Invalid {
                origin: origin.to_string(),
                field,
                value,
                expected,
            },
            other => other,
        }
    }
}

impl fmt::Display for ParamsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Io { origin, message } => write!(f, "{origin}: cannot read: {message}"),
            Self::Parse { origin, message } => {
                write!(f, "{origin}: {}", message.trim().replace('\n', " "))
            }
            Self::Invalid {
                origin,
                field,
                value,
                expected,
            } => {
                if origin.is_empty() {
                    write!(f, "{field} = {value} {expected}")
                } else {
                    write!(f, "{origin}: {field} = {value} {expected}")
                }
            }
        }
    }
}

impl std::error::Error for ParamsError {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_one_inertias_are_consistent_with_uniform_bodies() {
        for p in [RobotParams::nominal(), RobotParams::actual()] {
            let pl = p.platform;
            let disk = pl.mass * pl.radius * pl.radius / 2.0;
            assert!((pl.inertia - disk).abs() < 1e-9, "platform {pl:?}");
            for l in p.links() {
                let rod = l.mass * l.length * l.length / 3.0;
                // TABLE I prints four decimals.
                assert!((l.inertia - rod).abs() <= 5e-5, "link {l:?}: {rod}");
                let com = l.mass * l.length * l.length / 12.0;
                assert!((l.inertia_com() - com).abs() <= 5e-5);
            }
        }
        // The check `docs/paper-corrections.md` spells out (TABLE I lists m l²/3).
        assert!((5.0f64 * 0.25 * 0.25 / 3.0 - 0.1042).abs() < 1e-4);
    }

    #[test]
    fn presets_validate_and_round_trip_through_toml() {
        for p in [RobotParams::nominal(), RobotParams::actual()] {
            p.validate().unwrap();
            let text = toml::to_string(&p).unwrap();
            let back = RobotParams::from_toml_str(&text, "<string>").unwrap();
            assert_eq!(back, p);
        }
        assert_eq!(RobotParams::default(), RobotParams::nominal());
        assert_eq!(RobotParams::preset("actual"), Some(RobotParams::actual()));
        assert_eq!(RobotParams::preset("bogus"), None);
    }

    #[test]
    fn errors_name_the_field_and_the_range() {
        let mut p = RobotParams::nominal();
        p.link2.mass = -1.0;
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("link2.mass") && e.contains("> 0"), "{e}");

        let mut p = RobotParams::nominal();
        p.wheels.d = 0.15;
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("wheels.d") && e.contains("d/D"), "{e}");

        let mut p = RobotParams::nominal();
        p.platform.inertia = f64::NAN;
        assert!(p
            .validate()
            .unwrap_err()
            .to_string()
            .contains("platform.inertia"));

        let mut p = RobotParams::nominal();
        p.link1.inertia = 0.05; // below m l²/4
        assert!(p
            .validate()
            .unwrap_err()
            .to_string()
            .contains("link1.inertia"));

        let text = toml::to_string(&RobotParams::nominal())
            .unwrap()
            .replace("mass = 60.0", "mass = 0.0");
        let e = RobotParams::from_toml_str(&text, "robot.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("robot.toml: platform.mass"), "{e}");

        let e = RobotParams::from_toml_str("[platform]\nmas = 1\n", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("x.toml:") && e.contains("mas"), "{e}");
    }
}
