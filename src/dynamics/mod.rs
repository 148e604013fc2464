//! The dynamics engine: the paper's planar N-link eel with prescribed shape.
//!
//! Data flow: [`body::Body`] (constant model) + [`gait::Gait`] (shape over time) +
//! [`effects::EffectSet`] (forces) → [`eom::Dynamics`] (right-hand side) →
//! [`integrate`] (RK4 / Dormand–Prince) → [`simulate::SimResult`] (sampled, observed like the
//! camera sees it by [`observe`]). Nothing here touches OpenCV or files other than the model
//! and gait files.

pub mod body;
pub mod effects;
pub mod eom;
pub mod error;
pub mod gait;
pub mod integrate;
pub mod kinematics;
pub mod model;
pub mod observe;
pub mod servo;
pub mod simulate;

pub use body::{Body, DragMode};
pub use effects::EffectSet;
pub use error::DynError;
pub use gait::{Gait, GaitKind, Wave, WaveParams};
pub use integrate::{Method, Plan, StepPlan};
pub use simulate::{simulate, simulate_at, simulate_planned, SimConfig, SimResult, Start};
