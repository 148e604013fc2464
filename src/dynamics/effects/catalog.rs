//! The effect library: every effect a model file, `--effect` or a fit can name, with its
//! parameters (unit, bounds, the *off* value that gives back the paper's model, a default),
//! a physical description and its source. A closed list mapped once to trait objects; new
//! effects are one file implementing [`Effect`] plus one entry in [`CATALOG`]
//! (see ARCHITECTURE.md, "Add your own effect").

use super::added_mass::AddedMass;
use super::extra::{Current, FluidTorque, LinearDrag, TangentialDrag};
use super::{Effect, EffectSet, ServoLimit};
use crate::dynamics::body::Body;
use nalgebra::Vector2;

/// One parameter of an effect. SI units.
#[derive(Debug)]
pub struct ParamSpec {
    pub name: &'static str,
    pub unit: &'static str,
    pub lo: f64,
    pub hi: f64,
    /// The value that turns the effect off.
    pub off: f64,
    /// The value used when the effect is named without this parameter.
    pub default: f64,
    /// Whether `diagnose` estimates it. An option of the effect (`false`) stays at its
    /// default there: the data cannot tell it from the other parameters, or hardly see it at
    /// all (`fit --param` still takes it).
    pub search: bool,
}

/// What an effect contributes to a model.
pub enum Contribution {
    /// A force law added to the effect set.
    Force(Box<dyn Effect>),
    /// A change of the body (applied before any force law is built from it).
    Body(Box<dyn Fn(&mut Body)>),
    /// A limit on how fast the joints follow their commands.
    Servo(ServoLimit),
}

/// One entry of the library.
pub struct EffectDef {
    pub name: &'static str,
    pub description: &'static str,
    pub source: &'static str,
    pub params: &'static [ParamSpec],
    pub build: fn(&[f64]) -> Contribution,
}

impl std::fmt::Debug for EffectDef {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name)
    }
}

/// A parameter's spec (for the entries of [`CATALOG`] and effects' own `DEF`s).
pub const fn p(
    name: &'static str,
    unit: &'static str,
    lo: f64,
    hi: f64,
    off: f64,
    default: f64,
) -> ParamSpec {
    ParamSpec {
        name,
        unit,
        lo,
        hi,
        off,
        default,
        search: true,
    }
}

/// An option of an effect: like [`p`], but `diagnose` holds it at its default.
pub const fn opt(
    name: &'static str,
    unit: &'static str,
    lo: f64,
    hi: f64,
    off: f64,
    default: f64,
) -> ParamSpec {
    ParamSpec {
        search: false,
        ..p(name, unit, lo, hi, off, default)
    }
}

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
                    let l = &mut b.links[k];
                    l.half_length *= lf;
                    l.mass *= lf;
                    l.inertia *= lf * lf * lf;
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
        // rate ≥ 1000 rad/s with tau = 0 is the off value: no limit at all.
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

impl EffectInstance {
    /// `name` or `name:P=V,P=V` (other parameters take their defaults).
    pub fn parse(spec: &str) -> Result<EffectInstance, String> {
        let (name, rest) = spec.split_once(':').unwrap_or((spec, ""));
        let def = find(name.trim()).ok_or_else(|| {
            format!(
                "unknown effect `{name}`; known: {}",
                CATALOG
                    .iter()
                    .map(|d| d.name)
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })?;
        let mut values: Vec<f64> = def.params.iter().map(|p| p.default).collect();
        for kv in rest.split(',').filter(|s| !s.trim().is_empty()) {
            let (k, v) = kv
                .split_once('=')
                .ok_or_else(|| format!("effect `{name}`: `{kv}` is not PARAM=VALUE"))?;
            let i = def
                .params
                .iter()
                .position(|p| p.name == k.trim())
                .ok_or_else(|| {
                    format!(
                        "effect `{name}` has no parameter `{k}`; it has {}",
                        def.params
                            .iter()
                            .map(|p| p.name)
                            .collect::<Vec<_>>()
                            .join(", ")
                    )
                })?;
            let x: f64 = v
                .trim()
                .parse()
                .map_err(|_| format!("effect `{name}`: `{v}` is not a number"))?;
            let ps = &def.params[i];
            if !(ps.lo..=ps.hi).contains(&x) {
                return Err(format!(
                    "effect `{name}`: {} = {x} {} is outside [{}, {}]",
                    ps.name, ps.unit, ps.lo, ps.hi
                ));
            }
            values[i] = x;
        }
        Ok(EffectInstance { def, values })
    }
    /// The instance with every parameter at its off value (the baseline).
    pub fn off(def: &'static EffectDef) -> EffectInstance {
        EffectInstance {
            def,
            values: def.params.iter().map(|p| p.off).collect(),
        }
    }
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

/// The `[[effect]]` tables of a model file: `name = "current"` and parameter values, e.g.
/// `V_x = 0.01`.
pub fn effects_from_model_file(
    path: &std::path::Path,
) -> Result<Vec<EffectInstance>, crate::dynamics::DynError> {
    let err = |m: String| crate::dynamics::DynError::Parse {
        path: path.to_path_buf(),
        message: m,
    };
    let text = std::fs::read_to_string(path).map_err(|e| crate::dynamics::DynError::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    let v: toml::Table = toml::from_str(&text).map_err(|e| err(e.to_string()))?;
    let Some(list) = v.get("effect") else {
        return Ok(Vec::new());
    };
    let list = list
        .as_array()
        .ok_or_else(|| err("`effect` must be an array of tables ([[effect]])".into()))?;
    let mut out = Vec::new();
    for (i, t) in list.iter().enumerate() {
        let t = t
            .as_table()
            .ok_or_else(|| err(format!("effect #{}: not a table", i + 1)))?;
        let name = t
            .get("name")
            .and_then(|n| n.as_str())
            .ok_or_else(|| err(format!("effect #{}: missing field `name`", i + 1)))?;
        let mut spec = name.to_string();
        let mut kv = Vec::new();
        for (k, val) in t {
            if k == "name" {
                continue;
            }
            let x = val
                .as_float()
                .or_else(|| val.as_integer().map(|i| i as f64))
                .ok_or_else(|| err(format!("effect `{name}`: `{k}` must be a number")))?;
            kv.push(format!("{k}={x}"));
        }
        if !kv.is_empty() {
            spec = format!("{spec}:{}", kv.join(","));
        }
        out.push(EffectInstance::parse(&spec).map_err(err)?);
    }
    Ok(out)
}
