//! placeholder while writing
use super::{Engine, SimOptions, SimResult};
use crate::error::{Error, Result};
use crate::model::Wing;
/// The rapier3d engine.
#[derive(Debug, Clone, Copy, Default)]
pub struct RapierEngine;
impl Engine for RapierEngine {
    fn simulate(&self, _wing: &Wing, _opts: &SimOptions) -> Result<SimResult> {
        Err(Error::Unstable("x".into()))
    }
}
