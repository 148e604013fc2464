//! A model file read once: the body (`[defaults]`, `[[link]]`, `[fluid]`) and its
//! `[[effect]]`s, or the built-in `reel2` without effects.

use super::body::Body;
use super::effects::catalog::{self, effects_from_tables, EffectDef, EffectInstance};
use super::effects::EffectSet;
use super::DynError;
use std::path::Path;

/// A model: the body (the paper's, or a model file's) and the effects added to it.
#[derive(Debug, Clone)]
pub struct Model {
    pub body: Body,
    pub effects: Vec<EffectInstance>,
    /// No servo parameter is being fitted (the servo, if any, held at measured values, as the
    /// diagnosis' physics stage holds it): a rate-limited servo's simulation may then replay
    /// its steps at `estimate::model::FIT_METHOD` (`estimate::model::method_for`).
    pub servo_fixed: bool,
}

impl Model {
    pub fn new(body: Body) -> Model {
        Model {
            body,
            effects: Vec::new(),
            servo_fixed: false,
        }
    }
    /// The body as the effects change it, and the effect set to simulate with.
    pub fn build(&self) -> (Body, EffectSet) {
        catalog::build(&self.body, &self.effects)
    }
    /// Whether the model behaves the same in any rotated and shifted frame (no current, no
    /// effect tied to the pool): a fit may then differentiate the initial pose by moving the
    /// prediction rigidly instead of simulating again.
    pub fn frame_invariant(&self) -> bool {
        let (_, effects) = self.build();
        effects.fluid_env().current == nalgebra::Vector2::zeros()
            && effects.effects.iter().all(|e| e.frame_invariant())
    }
    /// Whether the model behaves the same in any shifted frame: every effect's law is
    /// [`Effect::frame_invariant`] (a uniform current moves with the frame's origin, so it
    /// does not matter here, only for turns): shifting the initial pose then shifts the whole
    /// prediction.
    ///
    /// [`Effect::frame_invariant`]: crate::dynamics::effects::Effect::frame_invariant
    pub fn translation_invariant(&self) -> bool {
        let (_, effects) = self.build();
        effects.effects.iter().all(|e| e.frame_invariant())
    }
    /// Names of the effects beyond the paper's model.
    pub fn label(&self) -> String {
        if self.effects.is_empty() {
            "baseline".into()
        } else {
            self.effects
                .iter()
                .map(|e| e.def.name)
                .collect::<Vec<_>>()
                .join(" + ")
        }
    }
    /// The instance of `def` among the effects, added switched off when the model lacks it.
    pub(crate) fn effect_mut(&mut self, def: &'static EffectDef) -> &mut EffectInstance {
        if let Some(i) = self.effects.iter().position(|e| e.def.name == def.name) {
            &mut self.effects[i]
        } else {
            self.effects.push(EffectInstance::off(def));
            self.effects.last_mut().expect("just pushed")
        }
    }
}

impl Model {
    /// Read and parse `path` once; `None`: the built-in `reel2`, no effects.
    pub fn load(path: Option<&Path>) -> Result<Model, DynError> {
        let Some(p) = path else {
            return Ok(Model::new(Body::reel2()));
        };
        let text = std::fs::read_to_string(p).map_err(|e| DynError::Io {
            path: p.to_path_buf(),
            source: e,
        })?;
        crate::loads::parsed(p);
        Model::from_toml(&text, p)
    }

    /// Parse a model file's text; `path` is only used in messages.
    pub fn from_toml(text: &str, path: &Path) -> Result<Model, DynError> {
        let (body, tables) = Body::with_effect_tables(text, path)?;
        let effects = effects_from_tables(&tables, path)?;
        Ok(Model {
            body,
            effects,
            servo_fixed: false,
        })
    }
}
