//! A model file read once: the body (`[defaults]`, `[[link]]`, `[fluid]`) and its
//! `[[effect]]`s, or the built-in `reel2` without effects.

use super::body::Body;
use super::effects::catalog::{effects_from_tables, EffectInstance};
use super::DynError;
use std::path::Path;

/// The physical model a file describes: the body and the effects beyond the paper's drag.
#[derive(Debug, Clone)]
pub struct ModelSpec {
    pub body: Body,
    pub effects: Vec<EffectInstance>,
}

impl ModelSpec {
    /// Read and parse `path` once; `None`: the built-in `reel2`, no effects.
    pub fn load(path: Option<&Path>) -> Result<ModelSpec, DynError> {
        let Some(p) = path else {
            return Ok(ModelSpec {
                body: Body::reel2(),
                effects: Vec::new(),
            });
        };
        let text = std::fs::read_to_string(p).map_err(|e| DynError::Io {
            path: p.to_path_buf(),
            source: e,
        })?;
        ModelSpec::from_toml(&text, p)
    }

    /// Parse a model file's text; `path` is only used in messages.
    pub fn from_toml(text: &str, path: &Path) -> Result<ModelSpec, DynError> {
        let (body, tables) = Body::with_effect_tables(text, path)?;
        let effects = effects_from_tables(&tables, path)?;
        Ok(ModelSpec { body, effects })
    }
}
