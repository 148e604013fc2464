//! The effect library: every effect a model file, `--effect` or a fit can name, with its
//! parameters (unit, bounds, the *off* value that gives back the paper's model, a default),
//! a physical description and its source. A closed list mapped once to trait objects; new
//! effects are one file implementing [`Effect`](super::Effect) plus one entry in [`CATALOG`]
//! (see ARCHITECTURE.md, "Add your own effect").

use super::added_mass::AddedMass;
use super::extra::{Current, FluidTorque, LinearDrag, TangentialDrag};
pub use super::spec::{opt, p, Contribution, EffectDef, ParamSpec};
use super::{EffectSet, ServoLimit};
use crate::dynamics::body::Body;
use nalgebra::Vector2;

/// Every effect eeltrack knows.
pub static CATALOG: &[EffectDef] = &[
    EffectDef {
        name: "current",
        description: "uniform water current; every fluid force uses the velocity relative to the water",
        source: "paper §5 (filtration currents); PHYSICS.md §4",
        params: &[p("V_x", "m/s", -0.5, 0.5, 0.0, 0.01), p("V_y", "m/s", -0.5, 0.5, 0.0, 0.01)],
        build: |v| Contribution::Force(Box::new(Current { v: Vector2::new(v[0], v[1]) })),
    },
    EffectDef {
        name: "tangential_drag",
        description: "quadratic drag along each link, F = −c_t u|u|",
        source: "Kelasidi et al., ICRA 2014 (c_t = ½ρπC_f(a+b)l)",
        params: &[p("c_t", "kg/m", 0.0, 10.0, 0.0, 0.05)],
        build: |v| Contribution::Force(Box::new(TangentialDrag { c_t: v[0] })),
    },
    EffectDef {
        name: "added_mass",
        description: "added mass normal to each link (and added inertia) in the mass matrix, with its reactive Munk-type forces",
        source: "Kelasidi et al., ICRA 2014; Newman, Marine Hydrodynamics §4",
        params: &[p("C_A", "-", 0.0, 5.0, 0.0, 1.0), opt("C_M", "-", 0.0, 5.0, 0.0, 1.0)],
        build: |v| Contribution::Force(Box::new(AddedMass { c_a: v[0], c_m: v[1] })),
    },
    EffectDef {
        name: "asymmetric",
        description: "head and tail links longer (length factor), head heavier and with more drag (mass, drag factors)",
        source: "paper §5 (end links ~50 % longer; battery in the head; trailing cable)",
        params: &[
            p("length_factor", "-", 0.3, 3.0, 1.0, 1.5),
            p("head_mass_factor", "-", 0.3, 5.0, 1.0, 1.5),
            p("head_drag_factor", "-", 0.3, 5.0, 1.0, 1.5),
        ],
        build: |v| {
            let (lf, mf, df) = (v[0], v[1], v[2]);
            Contribution::Body(Box::new(move |b: &mut Body| {
                let n = b.links.len();
                for k in [0, n - 1] {
                    b.links[k].scale_length(lf);
                }
                let h = &mut b.links[0];
                h.mass *= mf;
                h.inertia *= mf;
                h.drag_factor *= df;
            }))
        },
    },
    EffectDef {
        name: "servo_limit",
        description: "joints follow their commands at most at a slew rate, optionally through a first-order lag",
        source: "paper §3 (servos reach 45°/s in water)",
        // rate ≥ 1000 rad/s with tau = 0 is the off value: no limit at all (and below it, a
        // limit the gait never reaches changes nothing: the limiter follows its commands).
        params: &[p("rate", "rad/s", 0.05, 1e3, 1e3, std::f64::consts::FRAC_PI_4), opt("tau", "s", 0.0, 2.0, 0.0, 0.0)],
        build: |v| {
            if v[0] >= 1e3 && v[1] == 0.0 {
                Contribution::Body(Box::new(|_: &mut Body| {}))
            } else {
                Contribution::Servo(ServoLimit { rate: v[0], tau: v[1] })
            }
        },
    },
    EffectDef {
        name: "servo_lag",
        description: "joints follow their commands through a first-order lag (a position servo's time constant), without a slew limit",
        source: "a position servo's first-order response (paper §3 on servos; issue 11)",
        params: &[p("tau", "s", 0.0, 2.0, 0.0, 0.05)],
        build: |v| {
            if v[0] == 0.0 {
                Contribution::Body(Box::new(|_: &mut Body| {}))
            } else {
                Contribution::Servo(ServoLimit { rate: f64::INFINITY, tau: v[0] })
            }
        },
    },
    EffectDef {
        name: "fluid_torque",
        description: "torque on each link against its rotation, −Λ₂ω − Λ₃ω|ω|",
        source: "Kelasidi et al., ICRA 2014",
        params: &[p("lambda2", "N m s", 0.0, 1.0, 0.0, 1e-4), p("lambda3", "N m s²", 0.0, 1.0, 0.0, 1e-4)],
        build: |v| Contribution::Force(Box::new(FluidTorque { lambda2: v[0], lambda3: v[1] })),
    },
    EffectDef {
        name: "linear_drag",
        description: "linear (viscous) drag on each link, normal and tangential",
        source: "paper eq. 2 (linear law); PHYSICS.md §4",
        params: &[p("mu_n", "kg/s", 0.0, 10.0, 0.0, 0.05), opt("mu_t", "kg/s", 0.0, 10.0, 0.0, 0.0)],
        build: |v| Contribution::Force(Box::new(LinearDrag { mu_n: v[0], mu_t: v[1] })),
    },
    super::wake::DEF,
    super::ellipsoid::DEF,
];

pub fn find(name: &str) -> Option<&'static EffectDef> {
    CATALOG.iter().find(|d| d.name == name)
}

/// An effect with its parameter values.
#[derive(Debug, Clone)]
pub struct EffectInstance {
    pub def: &'static EffectDef,
    pub values: Vec<f64>,
}

/// An effect named or set wrongly (`--effect`, `--inject`, a model file's `[[effect]]`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EffectError {
    #[error("unknown effect `{name}`; known: {}", names().join(", "))]
    Unknown { name: String },
    #[error("effect `{effect}`: `{item}` is not PARAM=VALUE")]
    NotKeyValue { effect: String, item: String },
    #[error("effect `{effect}` has no parameter `{param}`; it has {}", known.join(", "))]
    UnknownParam {
        effect: String,
        param: String,
        known: Vec<&'static str>,
    },
    #[error("effect `{effect}`: `{text}` is not a number")]
    NotANumber { effect: String, text: String },
    #[error("effect `{effect}`: `{param}` is given twice; give each parameter once")]
    ParamTwice { effect: String, param: String },
    #[error("effect `{effect}` is named twice (in a model file's [[effect]] tables, by --effect, or one in each); name each effect once, with all its parameters")]
    Twice { effect: String },
    #[error("effect `{effect}`: {param} = {value} {unit} is outside [{lo}, {hi}]")]
    OutOfRange {
        effect: String,
        param: &'static str,
        value: f64,
        unit: &'static str,
        lo: f64,
        hi: f64,
    },
}

/// The names of every effect, in the library's order (for help texts and messages).
pub fn names() -> Vec<&'static str> {
    CATALOG.iter().map(|d| d.name).collect()
}

impl EffectInstance {
    /// `name` or `name:P=V,P=V` (other parameters take their defaults).
    pub fn parse(spec: &str) -> Result<EffectInstance, EffectError> {
        let (name, rest) = spec.split_once(':').unwrap_or((spec, ""));
        let def = find(name.trim()).ok_or_else(|| EffectError::Unknown {
            name: name.to_string(),
        })?;
        let mut values = Vec::new();
        for kv in rest.split(',').filter(|s| !s.trim().is_empty()) {
            let (k, v) = kv.split_once('=').ok_or_else(|| EffectError::NotKeyValue {
                effect: name.to_string(),
                item: kv.to_string(),
            })?;
            if !def.params.iter().any(|p| p.name == k.trim()) {
                return Err(EffectError::UnknownParam {
                    effect: name.to_string(),
                    param: k.to_string(),
                    known: def.params.iter().map(|p| p.name).collect(),
                });
            }
            let x: f64 = v.trim().parse().map_err(|_| EffectError::NotANumber {
                effect: name.to_string(),
                text: v.to_string(),
            })?;
            if values
                .iter()
                .any(|(q, _): &(&str, f64)| q.trim() == k.trim())
            {
                return Err(EffectError::ParamTwice {
                    effect: name.to_string(),
                    param: k.trim().to_string(),
                });
            }
            values.push((k, x));
        }
        Self::with_values(name, &values)
    }

    /// Effect `name` with the parameters `values` set (by name; the others at their
    /// defaults), each checked against its range.
    pub fn with_values(name: &str, values: &[(&str, f64)]) -> Result<EffectInstance, EffectError> {
        let def = find(name.trim()).ok_or_else(|| EffectError::Unknown {
            name: name.to_string(),
        })?;
        let mut out: Vec<f64> = def.params.iter().map(|p| p.default).collect();
        for &(k, x) in values {
            let i = def
                .params
                .iter()
                .position(|p| p.name == k.trim())
                .ok_or_else(|| EffectError::UnknownParam {
                    effect: name.to_string(),
                    param: k.to_string(),
                    known: def.params.iter().map(|p| p.name).collect(),
                })?;
            let ps = &def.params[i];
            if !(ps.lo..=ps.hi).contains(&x) {
                return Err(EffectError::OutOfRange {
                    effect: name.to_string(),
                    param: ps.name,
                    value: x,
                    unit: ps.unit,
                    lo: ps.lo,
                    hi: ps.hi,
                });
            }
            out[i] = x;
        }
        Ok(EffectInstance { def, values: out })
    }
    /// The instance with every parameter at its off value (the baseline).
    pub fn off(def: &'static EffectDef) -> EffectInstance {
        EffectInstance {
            def,
            values: def.params.iter().map(|p| p.off).collect(),
        }
    }
}

/// Refuse a list that names an effect twice: two `current` tables are not a current of their
/// sum, and which one a simulation should take is a guess.
pub fn check_unique(list: &[EffectInstance]) -> Result<(), EffectError> {
    for (i, e) in list.iter().enumerate() {
        if list[..i].iter().any(|o| o.def.name == e.def.name) {
            return Err(EffectError::Twice {
                effect: e.def.name.to_string(),
            });
        }
    }
    Ok(())
}

/// The body and effect set of the paper's model plus `extra` effects.
pub fn build(base: &Body, extra: &[EffectInstance]) -> (Body, EffectSet) {
    let mut body = base.clone();
    let mut forces = Vec::new();
    let mut servo: Option<ServoLimit> = None;
    for e in extra {
        match (e.def.build)(&e.values) {
            Contribution::Body(f) => f(&mut body),
            Contribution::Force(f) => forces.push(f),
            // Two servo effects (a slew limit and a lag) make one servo: the lower rate and
            // the longer lag.
            Contribution::Servo(s) => {
                servo = Some(match servo {
                    None => s,
                    Some(o) => ServoLimit {
                        rate: o.rate.min(s.rate),
                        tau: o.tau.max(s.tau),
                    },
                })
            }
        }
    }
    let mut set = EffectSet::baseline(&body);
    for f in forces {
        set.push(f);
    }
    set.servo = servo;
    (body, set)
}

/// Effects from a model file's `[[effect]]` tables (`name = "current"` and parameter values,
/// e.g. `V_x = 0.01`; the file is read by `dynamics::model`); `path` is only used in messages.
pub fn effects_from_tables(
    list: &[toml::Table],
    path: &std::path::Path,
) -> Result<Vec<EffectInstance>, crate::dynamics::DynError> {
    let err = |m: String| crate::dynamics::DynError::Parse {
        path: path.to_path_buf(),
        message: m,
    };
    let mut out = Vec::new();
    for (i, t) in list.iter().enumerate() {
        let name = t
            .get("name")
            .and_then(|n| n.as_str())
            .ok_or_else(|| err(format!("effect #{}: missing field `name`", i + 1)))?;
        let mut kv = Vec::new();
        for (k, val) in t {
            if k == "name" {
                continue;
            }
            let x = val
                .as_float()
                .or_else(|| val.as_integer().map(|i| i as f64))
                .ok_or_else(|| err(format!("effect `{name}`: `{k}` must be a number")))?;
            kv.push((k.as_str(), x));
        }
        let e = EffectInstance::with_values(name, &kv).map_err(|e| err(e.to_string()))?;
        out.push(e);
    }
    check_unique(&out).map_err(|e| err(e.to_string()))?;
    Ok(out)
}
