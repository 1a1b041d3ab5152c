//! # wing — flapfarm's domain crate
//!
//! Everything about one flapping wing, and nothing about networks or databases:
//!
//! | module | what it is for |
//! | --- | --- |
//! | [`model`] | the wing (phenotype) format: blades, joints, springs; JSON via serde; validation |
//! | [`morphospace`] | the genotype: a fixed-length gene vector, its bounds, and its expression into a [`Wing`] |
//! | [`fabrication`] | music-wire catalogue, snapping twist stiffness to a purchasable gauge, build sheets (Markdown, SVG) |
//! | [`stroke`] | stroke waveforms: sinusoid, smoothed triangle, constant-rate revolution |
//! | [`aero`] | quasi-steady blade-element aerodynamics (Sane & Dickinson 2002) |
//! | [`sim`] | the simulation engines behind one trait: reduced-coordinate chain (default) and rapier3d (reference) |
//! | [`metrics`] | the paper's sim2real metrics: C_MS and STR |
//!
//! ## Coordinates and units
//!
//! SI units throughout (m, kg, s, N, rad), with the unit in every field name. The base is
//! fixed at the origin, `z` points up (lift is the `+z` force on the base), the stroke
//! rotates the wing root about `z`. At stroke angle 0 the span lies along `+x`, the
//! spar (leading edge) is the top edge of the wing and the chord hangs down along `-z`,
//! so a wing at rest is a vertical plate: it makes lift only by twisting (passive
//! pitching).

pub mod aero;
pub mod error;
pub mod fabrication;
pub mod metrics;
pub mod model;
pub mod morphospace;
pub mod sim;
pub mod stroke;

pub use error::{Error, Result};
pub use model::{Blade, JointDof, Spring, Wing};
