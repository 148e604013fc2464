//! What an effect is to the library: its entry ([`EffectDef`]: name, description, source,
//! parameters with units, bounds, off value and default) and what it contributes to a model.
//! Effects' own files (`wake.rs`, …) build their `DEF` from these; `catalog` lists them.

use super::{Effect, ServoLimit};
use crate::dynamics::body::Body;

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

/// A parameter's spec (for the entries of `catalog::CATALOG` and effects' own `DEF`s).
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
