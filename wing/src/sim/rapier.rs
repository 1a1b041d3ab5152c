//! The rapier3d reference engine: the same wing model as [`super::chain`], built from
//! rapier3d 0.36.1 multibody joints (reduced coordinates), with the quasi-steady loads of
//! [`crate::aero`] applied as external forces every step. It exists to cross-validate the
//! chain engine and to carry later models (several wings, more DOFs) that the
//! special-purpose chain cannot. The model itself (aerodynamics, passive pitching, the
//! stiffness mapping, every parameter with units and sources) is described in
//! `docs/physics.md`; the rapier3d behaviours this code depends on are stated where
//! they matter.
//!
//! # Multibody
//!
//! A fixed base body; a **stroke link** joined to it by a *kinematic* revolute about z
//! (rapier never changes a kinematic DOF's velocity); then per blade, joined at the
//! outboard spar end of its inboard neighbour (blade 0 at `root_offset_m` along the
//! stroke link's x):
//!
//! * twist and bend elastic: revolute about the parent's span axis (x) to a **gimbal
//!   link**, then revolute about the twisted frame's z (chord axis) to the blade
//!   (rapier's multibody joints cannot have two free angular DOFs);
//! * one of them elastic: that revolute alone; both rigid: a fixed joint.
//!
//! Blade body frame = the blade frame of [`super`] (x span, y normal, z up, origin on the
//! spar at the inboard edge), so joint coordinates are the chain engine's q. Gimbal and
//! stroke links carry 1e-9 kg and 1e-13 kg·m² (rapier inverts body inertias; zero would be
//! a division by zero), ~1e-5 of the lightest blade, part of no reported quantity.
//!
//! # Forces and integration
//!
//! One rapier step per time step (`dt` = the period divided by a whole number of steps,
//! as in chain), one solver iteration, no colliders, gravity off in rapier (applied here
//! to the blade's true mass, since the rapier body also carries added mass). rapier
//! integrates semi-implicitly (velocities, then positions with the new velocities).
//!
//! * **Stroke, prescribed exactly.** Before every step the stroke coordinate is reset to
//!   φ(t) and its velocity to φ̇(t) (f32 round-off only). A kinematic DOF's acceleration
//!   does not enter rapier's equations, so its inertial effect −J_qᵀ M_b (J_φ φ̈) is
//!   applied as an external force −m_b φ̈ ẑ × c_b and torque −I_b φ̈ ẑ on each blade
//!   (the same term chain puts in as M_qφ φ̈).
//! * **Springs and dampers**: rapier's implicit multibody joint springs
//!   (`MultibodyJoint::set_spring`, backward Euler, h²k on the mass-matrix diagonal) and
//!   per-DOF dampers (`damping_mut`, h·c; rapier's default 0.1 N·m·s/rad
//!   overwritten). Chain uses θ = 0 (symplectic) for soft twist springs and θ = 1 otherwise;
//!   here every spring is θ = 1 — a first-order difference that vanishes as dt → 0
//!   (measured in `tests/physics_rapier.rs` and BENCHMARKS.md).
//! * **Aerodynamics**: [`crate::aero::blade_load`] on each blade from its pose and its
//!   velocity `J(link)·q̇` (the rigid body's own velocity is stale between steps), applied as force
//!   and torque about the blade's centre of mass; forces and torques reset every step
//!   (rapier keeps them across steps). Explicit in time (chain makes the normal aerodynamic damping implicit).
//! * **Added mass** (π/4)ρc² per span, at the same two Gauss stations as chain. rapier
//!   body masses are isotropic, so each station is given to the body as an *isotropic*
//!   point mass (implicit, stable however light the membrane), and the part that a flat
//!   plate does not have — the in-plane components — is taken back explicitly:
//!   +m_st (a_p − (n̂·a_p) n̂) at the station, with a_p the station's acceleration over the
//!   previous step. That correction has a gain m_a/(m + m_a) < 1 on its own error, so it
//!   is stable; twist and bend move the stations only along n̂, so it hardly feeds back.
//! * **Pitch end-stops** ([`super::stop`], the same [`super::PitchStop::engage`] linearisation
//!   as chain: engaged from the state at the start of the step, stiffness and damping
//!   implicit). rapier has no one-sided spring on a *sum* of joint coordinates, so after
//!   rapier's step the engaged stops are solved as a small implicit correction with
//!   rapier's own factored step matrix A = M + hC + h²K (`inv_augmented_mass`):
//!   v⁺ = v_free + A⁻¹ Σ_e J_e μ_e, with μ from the E×E system
//!   μ_e + d_e J_eᵀ A⁻¹ J μ = −h f_e − d_e J_eᵀ v_free (d_e = h²k + hc, f_e the stop
//!   force), and the positions moved by h·Δv. This is chain's system, split.
//!
//! # Read-back (same definitions as chain, from Newton–Euler on the true wing)
//!
//! With a = Δv/h over the step for every blade's centre of mass and stations:
//! lift = Σ_b [F_aero,z + Σ_st F_am,z − m_b a_b,z]; drive torque
//! τ = ẑ·Σ_b [c × m a + I α + ω × Iω − M_aero − c × m g − Σ_st p × F_am], with
//! F_am = −m_st (n̂·a_p) n̂ the added-mass force at the station's actual acceleration.
//! The recorder ([`super::record`]) then makes the [`SimResult`] exactly as for chain.
//!
//! rapier3d here is f32 (the crate's default build): positions carry ~1e-8 m, joint
//! angles ~1e-7 rad of round-off; results are deterministic (same build, same machine).
//!
//! # Agreement with chain, and cost (measured; BENCHMARKS.md, Simulator)
//!
//! Both engines are first order in dt. At dt = 0.25 ms they agree within 1 % on every
//! shipped wing (lift, power, peak torque; `tests/physics_rapier.rs`). At the default
//! 1 ms rapier's mean lift is 1.7–3.2 % below chain's on the shipped wings, its own
//! discretisation error (not the added mass, rotational force, rotational damping or
//! end-stops, each tested; not isolated: the explicit aerodynamic normal damping and
//! rapier's linearly implicit gyroscopic terms). On a wing that rides its pitch stop every reversal
//! (random-18 of the test) rapier's lift converges more slowly than chain's, probably
//! because the end-stop correction uses rapier's plain step matrix while rapier's own
//! solve used the gyroscopically augmented one, which rapier 0.36.1 does not expose.
//!
//! Cost: rapier3d is the published 0.36.1 from crates.io, so that the reference engine
//! is one anybody can rebuild. About half of its step goes to the multibody mass-matrix
//! assembly (`Multibody::update_mass_matrix`: dense JᵀMJ products over all generalised
//! coordinates for every link, though a link's jacobian is nonzero only in its own and
//! its ancestors' columns). `docs/rapier3d-mass-matrix.patch` is a change to rapier3d that
//! exploits that structure, with its measured effect; it is not part of this build.

use nalgebra::{DVector, DVectorView, Dyn, LU};
use rapier3d::prelude::{
    FixedJointBuilder, GenericJoint, MassProperties, Multibody, MultibodyJointHandle,
    MultibodyJointSet, PhysicsWorld, RevoluteJointBuilder, RigidBodyBuilder, RigidBodyHandle,
    RigidBodySet, Vector,
};

use super::record::{Recorder, Sample};
use super::stop::StopEngagement;
use super::{Engine, EngineKind, SimOptions, SimResult};
use crate::aero::{self, AeroLoad, BladeKinematics, added_mass_per_span_kg_per_m, cross, dot};
use crate::error::{Error, Result};
use crate::model::{Blade, Wing};
use crate::stroke::StrokeState;

/// The rapier3d multibody engine (see the module docs).
#[derive(Debug, Clone, Copy, Default)]
pub struct RapierEngine;

type V3 = [f64; 3];

/// Mass of the massless connector links (stroke link, gimbals), kg.
const CONNECTOR_MASS_KG: f32 = 1e-9;
/// Principal inertia of the connector links, kg·m².
const CONNECTOR_INERTIA_KG_M2: f32 = 1e-13;

#[inline]
fn v3(v: Vector) -> V3 {
    [f64::from(v.x), f64::from(v.y), f64::from(v.z)]
}
#[inline]
fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
#[inline]
fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline]
fn scale(s: f64, a: V3) -> V3 {
    [s * a[0], s * a[1], s * a[2]]
}
#[inline]
fn to_f32(a: V3) -> Vector {
    Vector::new(a[0] as f32, a[1] as f32, a[2] as f32)
}

/// One elastic joint DOF: the multibody link it belongs to and its generalised index.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct JointDof {
    link: usize,
    index: usize,
}

/// One blade's rapier handles and constant properties.
#[derive(Debug, Clone)]
struct BladeBody {
    body: RigidBodyHandle,
    /// Multibody link id of the blade body.
    link: usize,
    /// Columns of the blade link's body jacobian that can be nonzero (its own and its
    /// ancestors' DOFs: the leading `assembly id + ndofs`).
    jacobian_width: usize,
    twist: Option<JointDof>,
    bend: Option<JointDof>,
    /// True mass, kg, and principal inertia about the centre of mass (blade frame).
    mass_kg: f64,
    inertia_kg_m2: V3,
    /// The rapier body's mass and inertia (added-mass point masses included).
    rb_mass_kg: f64,
    rb_inertia_kg_m2: V3,
    /// Centre of mass in the blade frame, m.
    local_com_m: V3,
    /// Added-mass stations in the blade frame, m, each carrying `station_mass_kg`.
    stations_m: [V3; 2],
    station_mass_kg: f64,
    /// Stiffness of a twist spring integrated explicitly (θ = 0, chain's criterion),
    /// N·m/rad; 0 when the twist is rigid or its spring is rapier's implicit one.
    explicit_twist_nm_per_rad: f64,
}

/// World-frame state of one blade at one instant (f64).
#[derive(Debug, Clone, Copy, Default)]
struct BladeState {
    /// Rotation matrix columns: span (x), normal (y), up (z) axes.
    axes: [V3; 3],
    origin_m: V3,
    com_m: V3,
    com_velocity_m_per_s: V3,
    angular_velocity_rad_per_s: V3,
    stations_m: [V3; 2],
    station_velocity_m_per_s: [V3; 2],
}

/// External force and torque about the centre of mass on one blade, world frame.
#[derive(Debug, Clone, Copy, Default)]
struct Wrench {
    force_n: V3,
    torque_nm: V3,
}

/// The joint-angle figures of one step's [`Sample`], from the state at its start.
#[derive(Debug, Clone, Copy, Default)]
struct JointAngles {
    max_pitch_rad: f64,
    tip_pitch_rad: f64,
    max_joint_twist_rad: f64,
    max_bend_rad: f64,
}

/// Lift and drive torque of the true wing over one step (Newton–Euler read-back).
#[derive(Debug, Clone, Copy)]
struct Reaction {
    lift_n: f64,
    torque_nm: f64,
}

/// A built multibody wing.
struct Model {
    world: PhysicsWorld,
    handle: MultibodyJointHandle,
    stroke_link: usize,
    stroke_dof: usize,
    ndofs: usize,
    blades: Vec<BladeBody>,
}

fn connector() -> RigidBodyBuilder {
    RigidBodyBuilder::dynamic()
        .can_sleep(false)
        .additional_mass_properties(MassProperties::new(
            Vector::ZERO,
            CONNECTOR_MASS_KG,
            Vector::splat(CONNECTOR_INERTIA_KG_M2),
        ))
}

fn unbuilt(what: &str) -> Error {
    Error::Unstable(format!("rapier3d refused to build the multibody ({what})"))
}

/// The wing's multibody in `joints`.
fn multibody(
    joints: &mut MultibodyJointSet,
    handle: MultibodyJointHandle,
) -> Result<&mut Multibody> {
    joints
        .get_mut(handle)
        .map(|(mb, _)| mb)
        .ok_or_else(|| unbuilt("multibody"))
}

/// The coordinate of the single-DOF joint of `link` (a revolute's angle).
fn joint_coordinate(mb: &Multibody, link: usize, what: &str) -> Result<f32> {
    Ok(mb.link(link).ok_or_else(|| unbuilt(what))?.joint().coords()[3])
}

/// A world with one solver iteration, no CCD and no gravity (gravity is applied to the
/// true blade masses; the rapier bodies also carry added mass).
fn configured_world(dt_s: f64) -> PhysicsWorld {
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::ZERO;
    world.integration_parameters.dt = dt_s as f32;
    world.integration_parameters.num_solver_iterations = 1;
    world.integration_parameters.num_internal_pgs_iterations = 1;
    world.integration_parameters.max_ccd_substeps = 0;
    world
}

impl BladeBody {
    /// Adds the blade's rapier body (true mass plus the added-mass point masses) to
    /// `bodies`; its multibody links are found later by [`BladeBody::locate_dofs`].
    fn insert(bodies: &mut RigidBodySet, blade: &Blade, opts: &SimOptions, dt_s: f64) -> Self {
        let (m, l, c) = (blade.mass_kg, blade.span_m, blade.chord_m);
        let inertia = [
            m * c * c / 12.0,
            m * (l * l + c * c) / 12.0,
            m * l * l / 12.0,
        ];
        let mid_chord = (blade.pitch_axis_chords - 0.5) * c;
        let com = [l / 2.0, 0.0, mid_chord];
        let ms = added_mass_per_span_kg_per_m(&opts.aero, c) * l / 2.0;
        let [s0, s1] = aero::gauss_stations_m(l);
        let d = s1 - l / 2.0;
        let rb_inertia = [
            inertia[0],
            inertia[1] + 2.0 * ms * d * d,
            inertia[2] + 2.0 * ms * d * d,
        ];
        let rb_mass = m + 2.0 * ms;
        let body = bodies.insert(
            RigidBodyBuilder::dynamic()
                .can_sleep(false)
                .additional_mass_properties(MassProperties::new(
                    to_f32(com),
                    rb_mass as f32,
                    to_f32(rb_inertia),
                )),
        );
        BladeBody {
            body,
            link: 0,
            jacobian_width: 0,
            twist: None,
            bend: None,
            mass_kg: m,
            inertia_kg_m2: inertia,
            rb_mass_kg: rb_mass,
            rb_inertia_kg_m2: rb_inertia,
            local_com_m: com,
            stations_m: [[s0, 0.0, mid_chord], [s1, 0.0, mid_chord]],
            station_mass_kg: ms,
            explicit_twist_nm_per_rad: match blade.twist {
                Some(sp) if explicit_twist(sp.stiffness_nm_per_rad, blade, opts, dt_s) => {
                    sp.stiffness_nm_per_rad
                }
                _ => 0.0,
            },
        }
    }

    /// Finds the blade's link, jacobian width and elastic DOFs in the settled multibody.
    fn locate_dofs(
        &mut self,
        joints: &MultibodyJointSet,
        handle: MultibodyJointHandle,
        blade: &Blade,
    ) -> Result<()> {
        let link = joints
            .rigid_body_link(self.body)
            .ok_or_else(|| unbuilt("blade link"))?
            .id;
        let (mb, _) = joints.get(handle).ok_or_else(|| unbuilt("multibody"))?;
        self.link = link;
        let own = mb.link(link).ok_or_else(|| unbuilt("blade link id"))?;
        let own_dof = JointDof {
            link,
            index: own.assembly_id(),
        };
        self.jacobian_width = own_dof.index + own.joint().ndofs();
        match (blade.twist, blade.bend) {
            (Some(_), Some(_)) => {
                // Twist is the gimbal's DOF, the parent link of the blade's bend joint.
                let gimbal = own.parent_id().ok_or_else(|| unbuilt("gimbal"))?;
                let index = mb
                    .link(gimbal)
                    .ok_or_else(|| unbuilt("gimbal id"))?
                    .assembly_id();
                self.twist = Some(JointDof {
                    link: gimbal,
                    index,
                });
                self.bend = Some(own_dof);
            }
            (Some(_), None) => self.twist = Some(own_dof),
            (None, Some(_)) => self.bend = Some(own_dof),
            (None, None) => {}
        }
        Ok(())
    }

    /// Sets the dampers of the blade's elastic DOFs and rapier's implicit joint springs
    /// on all of them but an explicitly integrated twist.
    fn attach_springs(&self, mb: &mut Multibody, blade: &Blade) -> Result<()> {
        for (dof, spring) in [(self.twist, blade.twist), (self.bend, blade.bend)] {
            if let (Some(dof), Some(s)) = (dof, spring) {
                mb.damping_mut()[dof.index] = s.damping_nms_per_rad as f32;
                if Some(dof) == self.twist && self.explicit_twist_nm_per_rad > 0.0 {
                    continue;
                }
                mb.link_mut(dof.link)
                    .ok_or_else(|| unbuilt("spring link"))?
                    .joint
                    .set_spring(3, s.stiffness_nm_per_rad as f32, 0.0);
            }
        }
        Ok(())
    }

    /// The blade's external wrench for the step, from its state `s` at the start:
    /// aerodynamics, gravity on the true mass, the stroke acceleration's inertial term
    /// and the in-plane added-mass correction from the stations' accelerations
    /// `station_acc` over the previous step.
    fn external_wrench(
        &self,
        s: &BladeState,
        load: &AeroLoad,
        gravity_m_per_s2: f64,
        phi_acc: f64,
        station_acc: &[V3; 2],
    ) -> Wrench {
        let mut force = load.force_n;
        let mut torque = sub(load.moment_origin_nm, cross(s.com_m, load.force_n));
        force[2] -= self.mass_kg * gravity_m_per_s2;
        // −m_b φ̈ ẑ × c_b and −I_b φ̈ ẑ: a kinematic DOF's acceleration is not in
        // rapier's equations.
        let zc = [-s.com_m[1] * phi_acc, s.com_m[0] * phi_acc, 0.0];
        force = sub(force, scale(self.rb_mass_kg, zc));
        torque = sub(
            torque,
            world_inertia_mul(&s.axes, self.rb_inertia_kg_m2, [0.0, 0.0, phi_acc]),
        );
        // The rapier body's added mass is isotropic; a flat plate's has no in-plane part.
        let n = s.axes[1];
        for (a, p) in station_acc.iter().zip(&s.stations_m) {
            let inplane = sub(*a, scale(dot(n, *a), n));
            let f = scale(self.station_mass_kg, inplane);
            force = add(force, f);
            torque = add(torque, cross(sub(*p, s.com_m), f));
        }
        Wrench {
            force_n: force,
            torque_nm: torque,
        }
    }

    /// The blade's share of lift and drive torque from its states at the start (`s0`)
    /// and end (`s1`) of the step; stores the stations' accelerations in `station_acc`
    /// for the next step's in-plane correction.
    fn reaction(
        &self,
        s0: &BladeState,
        s1: &BladeState,
        load: &AeroLoad,
        gravity_m_per_s2: f64,
        h: f64,
        station_acc: &mut [V3; 2],
    ) -> Reaction {
        let a = scale(
            1.0 / h,
            sub(s1.com_velocity_m_per_s, s0.com_velocity_m_per_s),
        );
        let alpha = scale(
            1.0 / h,
            sub(s1.angular_velocity_rad_per_s, s0.angular_velocity_rad_per_s),
        );
        let w = s0.angular_velocity_rad_per_s;
        let ia = world_inertia_mul(&s0.axes, self.inertia_kg_m2, alpha);
        let iw = world_inertia_mul(&s0.axes, self.inertia_kg_m2, w);
        let ma = scale(self.mass_kg, a);
        let mut tz = cross(s0.com_m, ma)[2] + ia[2] + cross(w, iw)[2]
            - load.moment_origin_nm[2]
            - cross(s0.com_m, [0.0, 0.0, -self.mass_kg * gravity_m_per_s2])[2];
        let mut fz = load.force_n[2] - ma[2];
        let n = s0.axes[1];
        for (st_i, acc) in station_acc.iter_mut().enumerate() {
            let ap = scale(
                1.0 / h,
                sub(
                    s1.station_velocity_m_per_s[st_i],
                    s0.station_velocity_m_per_s[st_i],
                ),
            );
            *acc = ap;
            let fam = scale(-self.station_mass_kg * dot(n, ap), n);
            fz += fam[2];
            tz -= cross(s0.stations_m[st_i], fam)[2];
        }
        Reaction {
            lift_n: fz,
            torque_nm: tz,
        }
    }
}

/// Joins `body` to `parent` at `anchor` (in the parent's frame) with the blade's
/// joints: twist about the parent's span axis, bend about the chord axis, both through
/// a gimbal link (rapier's multibody joints cannot have two free angular DOFs),
/// or a fixed joint when both are rigid.
fn join_blade(
    world: &mut PhysicsWorld,
    parent: RigidBodyHandle,
    body: RigidBodyHandle,
    anchor: Vector,
    blade: &Blade,
) -> Result<()> {
    let insert = |joints: &mut MultibodyJointSet,
                  a: RigidBodyHandle,
                  b: RigidBodyHandle,
                  j: GenericJoint| {
        joints
            .insert(a, b, j, true)
            .ok_or_else(|| unbuilt("blade joint"))
    };
    match (blade.twist.is_some(), blade.bend.is_some()) {
        (true, true) => {
            let gimbal = world.bodies.insert(connector());
            let joints = &mut world.multibody_joints;
            let tw = RevoluteJointBuilder::new(Vector::X).local_anchor1(anchor);
            insert(joints, parent, gimbal, tw.build().into())?;
            let bd = RevoluteJointBuilder::new(Vector::Z);
            insert(joints, gimbal, body, bd.build().into())?
        }
        (true, false) => {
            let tw = RevoluteJointBuilder::new(Vector::X).local_anchor1(anchor);
            insert(&mut world.multibody_joints, parent, body, tw.build().into())?
        }
        (false, true) => {
            let bd = RevoluteJointBuilder::new(Vector::Z).local_anchor1(anchor);
            insert(&mut world.multibody_joints, parent, body, bd.build().into())?
        }
        (false, false) => {
            let fx = FixedJointBuilder::new().local_anchor1(anchor);
            insert(&mut world.multibody_joints, parent, body, fx.build().into())?
        }
    };
    Ok(())
}

impl Model {
    fn new(wing: &Wing, opts: &SimOptions, dt_s: f64) -> Result<Self> {
        let mut world = configured_world(dt_s);
        let base = world.bodies.insert(RigidBodyBuilder::fixed());
        let stroke = world.bodies.insert(connector());
        let handle = world
            .multibody_joints
            .insert_kinematic(base, stroke, RevoluteJointBuilder::new(Vector::Z), true)
            .ok_or_else(|| unbuilt("stroke joint"))?;
        let mut blades = Vec::with_capacity(wing.blades.len());
        // Blade 0 hangs at `root_offset_m` along the stroke link's x, every other blade at
        // the outboard spar end of its inboard neighbour.
        let mut parent = stroke;
        let mut anchor = Vector::new(wing.root_offset_m as f32, 0.0, 0.0);
        for blade in &wing.blades {
            let body = BladeBody::insert(&mut world.bodies, blade, opts, dt_s);
            join_blade(&mut world, parent, body.body, anchor, blade)?;
            parent = body.body;
            anchor = Vector::new(blade.span_m as f32, 0.0, 0.0);
            blades.push(body);
        }
        // A fixed-root multibody starts with 6 root DOFs: a dt = 0 step settles it.
        world.integration_parameters.dt = 0.0;
        world.step();
        world.integration_parameters.dt = dt_s as f32;

        let (mb, stroke_link) = world
            .multibody_joints
            .get_mut(handle)
            .ok_or_else(|| unbuilt("stroke link"))?;
        let stroke_dof = mb
            .link(stroke_link)
            .ok_or_else(|| unbuilt("stroke link id"))?
            .assembly_id();
        let ndofs = mb.ndofs();
        // rapier's default joint damping is 0.1 N·m·s/rad.
        mb.damping_mut().fill(0.0);
        for (blade, body) in wing.blades.iter().zip(blades.iter_mut()) {
            body.locate_dofs(&world.multibody_joints, handle, blade)?;
            body.attach_springs(multibody(&mut world.multibody_joints, handle)?, blade)?;
        }
        Ok(Model {
            world,
            handle,
            stroke_link,
            stroke_dof,
            ndofs,
            blades,
        })
    }

    /// World-frame state of every blade, from the current link poses and `J·q̇`.
    fn blade_states(&mut self, out: &mut [BladeState]) -> Result<()> {
        let mb = multibody(&mut self.world.multibody_joints, self.handle)?;
        let qd = mb.generalized_velocity();
        for (b, st) in self.blades.iter().zip(out.iter_mut()) {
            let pose = mb
                .link(b.link)
                .ok_or_else(|| unbuilt("blade link"))?
                .local_to_world();
            let rot = pose.rotation;
            st.axes = [
                v3(rot * Vector::X),
                v3(rot * Vector::Y),
                v3(rot * Vector::Z),
            ];
            st.origin_m = v3(pose.translation);
            let local = |p: V3| -> V3 {
                add(
                    st.origin_m,
                    add(
                        add(scale(p[0], st.axes[0]), scale(p[1], st.axes[1])),
                        scale(p[2], st.axes[2]),
                    ),
                )
            };
            st.com_m = local(b.local_com_m);
            // J·q̇ (f32, as rapier), over the columns that can be nonzero.
            let j = mb.body_jacobian(b.link).as_slice();
            let mut acc = [0.0f32; 6];
            for (c, col) in j.chunks_exact(6).take(b.jacobian_width).enumerate() {
                let qc = qd[c];
                for (a, x) in acc.iter_mut().zip(col) {
                    *a += x * qc;
                }
            }
            let vel = acc.map(f64::from);
            st.com_velocity_m_per_s = [vel[0], vel[1], vel[2]];
            st.angular_velocity_rad_per_s = [vel[3], vel[4], vel[5]];
            for k in 0..2 {
                let p = local(b.stations_m[k]);
                st.stations_m[k] = p;
                st.station_velocity_m_per_s[k] = add(
                    st.com_velocity_m_per_s,
                    cross(st.angular_velocity_rad_per_s, sub(p, st.com_m)),
                );
            }
        }
        Ok(())
    }

    /// Replaces every blade's external force and torque with `wrenches` (rapier keeps
    /// forces across steps unless reset).
    fn apply_wrenches(&mut self, wrenches: &[Wrench]) {
        for (b, w) in self.blades.iter().zip(wrenches) {
            let rb = &mut self.world.bodies[b.body];
            rb.reset_forces(false);
            rb.reset_torques(false);
            rb.add_force(to_f32(w.force_n), false);
            rb.add_torque(to_f32(w.torque_nm), false);
        }
    }
}

/// Chain's per-spring implicitness rule: a twist spring whose blade alone (pitch inertia
/// about the spar, added mass included) has h²k/I < 0.1 is integrated explicitly
/// (symplectic Euler, no numerical damping of the pitching); every other spring by
/// rapier's backward-Euler joint spring.
fn explicit_twist(k: f64, blade: &Blade, opts: &SimOptions, h: f64) -> bool {
    let (c, x0) = (blade.chord_m, blade.pitch_axis_chords);
    let arm = c * (0.5 - x0);
    let inertia = blade.mass_kg * c * c * (1.0 / 3.0 - x0 + x0 * x0)
        + added_mass_per_span_kg_per_m(&opts.aero, c) * blade.span_m * arm * arm;
    h * h * k < 0.1 * inertia
}

/// I·w for a body with principal inertia `inertia` in the frame whose columns are `axes`.
#[inline]
fn world_inertia_mul(axes: &[V3; 3], inertia: V3, w: V3) -> V3 {
    let mut out = [0.0; 3];
    for k in 0..3 {
        out = add(out, scale(inertia[k] * dot(axes[k], w), axes[k]));
    }
    out
}

/// The aerodynamic kinematics of a blade in state `s` (chord axis from the leading
/// edge to the trailing edge, i.e. −z of the blade frame).
fn blade_kinematics(s: &BladeState) -> BladeKinematics {
    BladeKinematics {
        origin_m: s.origin_m,
        span_axis: s.axes[0],
        chord_axis: scale(-1.0, s.axes[2]),
        normal: s.axes[1],
        origin_velocity_m_per_s: add(
            s.com_velocity_m_per_s,
            cross(s.angular_velocity_rad_per_s, sub(s.origin_m, s.com_m)),
        ),
        angular_velocity_rad_per_s: s.angular_velocity_rad_per_s,
    }
}

/// An engaged pitch end-stop: J (1 on the listed generalised indices) and its
/// linearised terms at the start of the step.
#[derive(Debug, Clone)]
struct Engaged {
    dofs: Vec<usize>,
    stop: StopEngagement,
}

/// W = A⁻¹ J for every engaged stop, from rapier's factored step matrix `lu` of the
/// `n` non-kinematic DOFs (generalised index i ↔ matrix row i − 1: the kinematic stroke
/// DOF, index 0, is not in A). `None` if A is singular.
fn stop_responses(
    lu: &LU<f32, Dyn, Dyn>,
    engaged: &[Engaged],
    n: usize,
) -> Option<Vec<DVector<f32>>> {
    let mut w = Vec::with_capacity(engaged.len());
    for e in engaged {
        let mut col = DVector::<f32>::zeros(n);
        for &i in &e.dofs {
            col[i - 1] = 1.0;
        }
        if !lu.solve_mut(&mut col) {
            return None;
        }
        w.push(col);
    }
    Some(w)
}

/// The stops' impulses μ from the E×E system μ_e + d_e J_eᵀ W μ = −h f_e − d_e J_eᵀ v_free.
/// `None` if the system is singular.
fn stop_impulses(
    engaged: &[Engaged],
    w: &[DVector<f32>],
    vfree: DVectorView<'_, f32>,
    h: f64,
) -> Option<Vec<f64>> {
    let ne = engaged.len();
    let mut s = vec![0.0f64; ne * ne];
    let mut r = vec![0.0f64; ne];
    for (a, ea) in engaged.iter().enumerate() {
        let jv: f64 = ea.dofs.iter().map(|&i| f64::from(vfree[i])).sum();
        r[a] = -h * ea.stop.force - ea.stop.diag * jv;
        for (c, wc) in w.iter().enumerate() {
            let jw: f64 = ea.dofs.iter().map(|&i| f64::from(wc[i - 1])).sum();
            s[a * ne + c] = ea.stop.diag * jw + if a == c { 1.0 } else { 0.0 };
        }
    }
    solve_dense(&mut s, &mut r, ne).then_some(r)
}

/// Solve the small dense system `a x = b` (row-major n×n) by Gaussian elimination with
/// partial pivoting, in place. Returns false if singular.
fn solve_dense(a: &mut [f64], b: &mut [f64], n: usize) -> bool {
    for col in 0..n {
        let mut piv = col;
        for r in col + 1..n {
            if a[r * n + col].abs() > a[piv * n + col].abs() {
                piv = r;
            }
        }
        if a[piv * n + col] == 0.0 || !a[piv * n + col].is_finite() {
            return false;
        }
        if piv != col {
            for k in 0..n {
                a.swap(col * n + k, piv * n + k);
            }
            b.swap(col, piv);
        }
        let d = a[col * n + col];
        for r in col + 1..n {
            let f = a[r * n + col] / d;
            if f != 0.0 {
                for k in col..n {
                    a[r * n + k] -= f * a[col * n + k];
                }
                b[r] -= f * b[col];
            }
        }
    }
    for r in (0..n).rev() {
        let mut s = b[r];
        for k in r + 1..n {
            s -= a[r * n + k] * b[k];
        }
        b[r] = s / a[r * n + r];
    }
    true
}

/// One evaluation: the model, the blade states at both ends of the step and the scratch
/// space of a step, allocated once.
struct Run<'a> {
    wing: &'a Wing,
    opts: &'a SimOptions,
    h: f64,
    model: Model,
    /// Blade states at the start and at the end of the step.
    now: Vec<BladeState>,
    next: Vec<BladeState>,
    /// Station accelerations over the previous step (for the in-plane added-mass
    /// correction), world frame.
    station_acc: Vec<[V3; 2]>,
    loads: Vec<AeroLoad>,
    wrenches: Vec<Wrench>,
    engaged: Vec<Engaged>,
    /// Generalised displacement handed to rapier to reset the stroke coordinate.
    disp: Vec<f32>,
    /// Joint coordinates and rates at the start of the step (f64 copies of rapier's).
    q: Vec<f64>,
    qd: Vec<f64>,
    /// Twist DOFs from the root to the current blade (an accumulated-pitch stop's J).
    inboard_twists: Vec<usize>,
}

impl<'a> Run<'a> {
    fn new(wing: &'a Wing, opts: &'a SimOptions, h: f64) -> Result<Self> {
        let model = Model::new(wing, opts, h)?;
        let nb = wing.blades.len();
        let ndofs = model.ndofs;
        Ok(Run {
            wing,
            opts,
            h,
            model,
            now: vec![BladeState::default(); nb],
            next: vec![BladeState::default(); nb],
            station_acc: vec![[[0.0f64; 3]; 2]; nb],
            loads: vec![AeroLoad::default(); nb],
            wrenches: vec![Wrench::default(); nb],
            engaged: Vec::new(),
            disp: vec![0.0f32; ndofs],
            q: vec![0.0f64; ndofs],
            qd: vec![0.0f64; ndofs],
            inboard_twists: Vec::with_capacity(nb),
        })
    }

    /// Number of elastic DOFs (twist and bend joints), for the recorder.
    fn elastic_dofs(&self) -> usize {
        self.model
            .blades
            .iter()
            .map(|b| usize::from(b.twist.is_some()) + usize::from(b.bend.is_some()))
            .sum()
    }

    /// Advances the wing from `t` to `t + h` and returns the step's sample.
    fn step(&mut self, t: f64) -> Result<Sample> {
        let st = self.opts.stroke.state(t);
        let stroke_error_rad = self.prescribe_stroke(&st)?;
        self.read_joint_coordinates()?;
        self.model.blade_states(&mut self.now)?;
        let angles = self.engage_pitch_stops();
        self.compute_wrenches(st.accel_rad_per_s2);
        self.add_explicit_twist_springs(st.angle_rad);
        self.model.apply_wrenches(&self.wrenches);
        self.model.world.step();
        if !self.engaged.is_empty() {
            self.correct_for_stops(t)?;
        }
        let reaction = self.read_back(t)?;
        if self.q.iter().any(|x| x.abs() > 1e3) {
            return Err(Error::Unstable(format!(
                "joint angle beyond 1000 rad at t = {t:.4} s"
            )));
        }
        Ok(Sample {
            t_s: t,
            stroke_rad: st.angle_rad,
            stroke_rate_rad_per_s: st.rate_rad_per_s,
            lift_n: reaction.lift_n,
            torque_nm: reaction.torque_nm,
            max_pitch_rad: angles.max_pitch_rad,
            tip_pitch_rad: angles.tip_pitch_rad,
            max_joint_twist_rad: angles.max_joint_twist_rad,
            max_bend_rad: angles.max_bend_rad,
            stroke_error_rad,
        })
    }

    /// Resets the stroke coordinate to φ(t) and its velocity to φ̇(t), then updates the
    /// link poses and jacobians. Returns the coordinate's remaining error, rad (f32
    /// round-off).
    fn prescribe_stroke(&mut self, st: &StrokeState) -> Result<f64> {
        let model = &mut self.model;
        let mb = multibody(&mut model.world.multibody_joints, model.handle)?;
        let coord = joint_coordinate(mb, model.stroke_link, "stroke link")?;
        self.disp.fill(0.0);
        self.disp[model.stroke_dof] = (st.angle_rad - f64::from(coord)) as f32;
        mb.apply_displacements(&self.disp);
        let reset = joint_coordinate(mb, model.stroke_link, "stroke link")?;
        mb.generalized_velocity_mut()[model.stroke_dof] = st.rate_rad_per_s as f32;
        mb.forward_kinematics(&model.world.bodies, false);
        Ok((f64::from(reset) - st.angle_rad).abs())
    }

    /// Copies the elastic joints' coordinates and rates into `q` and `qd`.
    fn read_joint_coordinates(&mut self) -> Result<()> {
        let mb = multibody(&mut self.model.world.multibody_joints, self.model.handle)?;
        for b in &self.model.blades {
            for dof in [b.twist, b.bend].into_iter().flatten() {
                self.q[dof.index] = f64::from(joint_coordinate(mb, dof.link, "joint link")?);
                self.qd[dof.index] = f64::from(mb.generalized_velocity()[dof.index]);
            }
        }
        Ok(())
    }

    /// Collects the pitch end-stops engaged this step (chain's rule, from the state at
    /// its start): one per twist joint and one per blade on its accumulated pitch.
    fn engage_pitch_stops(&mut self) -> JointAngles {
        let (stop, h) = (self.opts.pitch_stop, self.h);
        let (q, qd) = (&self.q, &self.qd);
        self.engaged.clear();
        self.inboard_twists.clear();
        let mut angles = JointAngles::default();
        let mut pitch = 0.0;
        let mut rate = 0.0;
        for b in &self.model.blades {
            if let Some(bend) = b.bend {
                angles.max_bend_rad = angles.max_bend_rad.max(q[bend.index].abs());
            }
            if let Some(twist) = b.twist {
                let i = twist.index;
                angles.max_joint_twist_rad = angles.max_joint_twist_rad.max(q[i].abs());
                pitch += q[i];
                rate += qd[i];
                self.inboard_twists.push(i);
                if let Some(e) = stop.engage(q[i], qd[i], stop.joint_angle_rad, h) {
                    self.engaged.push(Engaged {
                        dofs: vec![i],
                        stop: e,
                    });
                }
                if let Some(e) = stop.engage(pitch, rate, stop.pitch_angle_rad, h) {
                    self.engaged.push(Engaged {
                        dofs: self.inboard_twists.clone(),
                        stop: e,
                    });
                }
            }
            angles.max_pitch_rad = angles.max_pitch_rad.max(pitch.abs());
        }
        angles.tip_pitch_rad = pitch;
        angles
    }

    /// Every blade's aerodynamic load and external wrench at the start of the step.
    fn compute_wrenches(&mut self, phi_acc: f64) {
        let g = self.opts.gravity_m_per_s2;
        for (k, (b, s)) in self.model.blades.iter().zip(&self.now).enumerate() {
            let load =
                aero::blade_load(&self.opts.aero, &self.wing.blades[k], &blade_kinematics(s));
            self.loads[k] = load;
            self.wrenches[k] = b.external_wrench(s, &load, g, phi_acc, &self.station_acc[k]);
        }
    }

    /// Explicit twist springs: a torque pair about the joint axis (the parent's span
    /// axis; the stroke link's x for blade 0) on the blade and its parent. It is
    /// orthogonal to the blade's bend axis, so it loads the twist DOF only.
    fn add_explicit_twist_springs(&mut self, stroke_angle_rad: f64) {
        for k in 0..self.model.blades.len() {
            let kt = self.model.blades[k].explicit_twist_nm_per_rad;
            if kt == 0.0 {
                continue;
            }
            let Some(twist) = self.model.blades[k].twist else {
                continue;
            };
            let axis = if k == 0 {
                let (sn, cs) = stroke_angle_rad.sin_cos();
                [cs, sn, 0.0]
            } else {
                self.now[k - 1].axes[0]
            };
            let tau = scale(-kt * self.q[twist.index], axis);
            self.wrenches[k].torque_nm = add(self.wrenches[k].torque_nm, tau);
            if k > 0 {
                self.wrenches[k - 1].torque_nm = sub(self.wrenches[k - 1].torque_nm, tau);
            }
        }
    }

    /// The engaged end-stops as an implicit correction of rapier's step with its own
    /// factored step matrix A: v⁺ = v_free + W μ, positions moved by h·Δv.
    fn correct_for_stops(&mut self, t: f64) -> Result<()> {
        let h = self.h;
        let ndofs = self.model.ndofs;
        let mb = multibody(&mut self.model.world.multibody_joints, self.model.handle)?;
        let n = ndofs - 1;
        let w = stop_responses(mb.inv_augmented_mass(), &self.engaged, n)
            .ok_or_else(|| Error::Unstable(format!("singular step matrix at t = {t:.4} s")))?;
        let mu = stop_impulses(&self.engaged, &w, mb.generalized_velocity(), h)
            .ok_or_else(|| Error::Unstable(format!("singular end-stop system at t = {t:.4} s")))?;
        let mut dv = vec![0.0f32; ndofs];
        for (c, wc) in w.iter().enumerate() {
            for i in 0..n {
                dv[i + 1] += (mu[c] * f64::from(wc[i])) as f32;
            }
        }
        {
            let mut v = mb.generalized_velocity_mut();
            for i in 1..ndofs {
                v[i] += dv[i];
            }
        }
        for x in &mut dv {
            *x *= h as f32;
        }
        mb.apply_displacements(&dv);
        mb.forward_kinematics(&self.model.world.bodies, false);
        Ok(())
    }

    /// Lift and drive torque from the new state, with the stroke at its new rate
    /// φ̇(t + h) (rapier leaves a kinematic DOF's velocity as it was set).
    fn read_back(&mut self, t: f64) -> Result<Reaction> {
        let mb = multibody(&mut self.model.world.multibody_joints, self.model.handle)?;
        mb.generalized_velocity_mut()[self.model.stroke_dof] =
            self.opts.stroke.state(t + self.h).rate_rad_per_s as f32;
        self.model.blade_states(&mut self.next)?;
        let g = self.opts.gravity_m_per_s2;
        let mut total = Reaction {
            lift_n: 0.0,
            torque_nm: 0.0,
        };
        for (k, b) in self.model.blades.iter().enumerate() {
            let r = b.reaction(
                &self.now[k],
                &self.next[k],
                &self.loads[k],
                g,
                self.h,
                &mut self.station_acc[k],
            );
            total.lift_n += r.lift_n;
            total.torque_nm += r.torque_nm;
        }
        Ok(total)
    }
}

impl Engine for RapierEngine {
    fn simulate(&self, wing: &Wing, opts: &SimOptions) -> Result<SimResult> {
        // A profile is applied to the inputs; the engine itself never sees one.
        let (wing, opts) = super::profile::applied(wing, opts)?;
        let (wing, opts) = (&*wing, &opts);
        wing.validate()?;
        let steps_per_cycle = opts.validate()?;
        let h = opts.effective_dt_s(steps_per_cycle);
        let mut run = Run::new(wing, opts, h)?;
        let mut recorder = Recorder::for_options(opts, steps_per_cycle, h, run.elastic_dofs());
        for step in 0..recorder.total_steps() {
            let sample = run.step(step as f64 * h)?;
            recorder.push(&sample)?;
        }
        Ok(recorder.finish(EngineKind::Rapier))
    }
}
