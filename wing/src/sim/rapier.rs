//! The rapier3d reference engine — not implemented in this build.
//!
//! The design (DESIGN.md, RAPIER-NOTES.md) calls for a second engine on rapier3d 0.36.1
//! multibody joints, with the quasi-steady loads of [`crate::aero`] applied as external
//! forces each step, to cross-validate the chain engine. It has not been written yet, so
//! selecting it is a clear error rather than a silent fallback to the chain engine: a
//! campaign that asks for `rapier` must not receive chain results labelled as rapier.

use super::{Engine, SimOptions, SimResult};
use crate::error::{Error, Result};
use crate::model::Wing;

/// The rapier3d multibody engine (not available yet: [`Engine::simulate`] returns
/// [`Error::Invalid`] for the `engine` field).
#[derive(Debug, Clone, Copy, Default)]
pub struct RapierEngine;

impl Engine for RapierEngine {
    fn simulate(&self, wing: &Wing, opts: &SimOptions) -> Result<SimResult> {
        wing.validate()?;
        opts.validate()?;
        Err(Error::invalid(
            "engine",
            "the rapier3d reference engine is not implemented in this build; use \"chain\"",
        ))
    }
}
