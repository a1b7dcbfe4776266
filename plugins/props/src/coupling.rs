//! The fluid → body half of the two-way coupling: what force rapier is given.
//!
//! **Scheme.** Staggered, one coupling step per fixed step of the clock (the plugin asks
//! the engine to run its `Step` schedule once per fixed step, so a window's frame of four
//! steps couples four times; coupled once for all four, the force was 1/15 s old and a
//! floating ball was thrown out of the water). Below, a "frame" is that step: at the start
//! of frame n the fluid's
//! mean force and torque over frame n−1 (`Water::body_forces`, the impulse of every SPH
//! substep divided by the frame time) are applied to the rapier bodies, rapier steps the
//! frame (in steps of at most 1/60 s), and the bodies' motion from their pose at the start
//! of the frame to the one at its end is handed to the water, which moves their boundary
//! particles along it at every SPH substep (positions and velocities exact at both ends).
//! So the fluid never sees a body jump, whatever the frame time, and rapier's contact
//! solver works at the frame rate it is tuned for. The body → fluid half is in
//! `noctiluca_sph::boundary` (Akinci et al. 2012, eqs. 6, 10, 11).
//!
//! **Why it is stable.** A partitioned scheme with a lagged fluid force is unstable for
//! light bodies whatever the step: the fluid answers a body's acceleration a with an
//! added-mass force −m_a a (for a sphere m_a = ½ ρ0 V), so with the force of the previous
//! step m a_n = −m_a a_{n−1}, which grows when m_a > m — a ball lighter than half its
//! volume of water would shake itself apart (Causin, Gerbeau & Nobile 2005, "Added-mass
//! effect in the design of partitioned algorithms for fluid–structure problems", CMAME
//! 194). The cure used here is the artificial added mass of Förster, Wall & Ramm 2007
//! (CMAME 196) in its simplest form: the body is integrated with a virtual mass m_v on top
//! of its own, and the lagged added-mass force it replaces is given back from the last
//! acceleration,
//!
//!   (m + m_v) a_n = F_fluid + m g + m_v a_{n−1},
//!
//! so m a_n = −m_a a_{n−1} + … becomes a_n = −(m_a − m_v)/(m + m_v) · a_{n−1}, damped for
//! every m ≥ 0 as long as m_v > (m_a − m)/2, while a steady state (a = 0, floating or
//! resting) and steady motion are unchanged. We take m_v = C ρ0 V·w with C = ½ (the
//! sphere's added-mass coefficient; a cube's m_a ≈ 0.7 ρ0 V is still within the bound,
//! which asks m_v > 0.35 ρ0 V of a weightless body) and w the wetted share of the body's boundary particles (`BodyForce::wetted`),
//! so a body out of the water falls freely.
//!
//! Rapier keeps the body's true mass, so contacts and gravity are right. The equation above
//! is handed to it as an applied force F_a with m a_n = F_a,n + m g. Taking a_{n−1} as the
//! acceleration the non-contact forces gave, a_{n−1} = (F_a,n−1 + m g)/m, it reduces to
//!
//!   F_a,n = (F_fluid,n + k F_a,n−1) / (1 + k),   k = m_v / m,
//!
//! a first-order filter of the fluid force; the same with I_v = k I for the torque. Using
//! the non-contact acceleration matters: the measured one includes contact impulses, and
//! feeding those back would replay every bounce of a light prop in the next frame.
//! Errors of the fixed point decay as e_n = e_{n−1} (m_v − m_a)/(m + m_v) (tested below
//! on the model problem), and a steady force passes unchanged.
//!
//! **A limiter for the lightest props.** A splash's pressure impulse, measured over one
//! frame and applied over the next, can throw a prop lighter than one water particle
//! faster than any water in the tank (measured: a 7 g cube at 33 m/s in water never
//! faster than 17 m/s). The fluid's force is therefore cut so that it never accelerates a
//! prop beyond the fastest water of the last frame plus [`OVERTAKE_MARGIN`]; gravity and
//! contacts are not limited.
use glam::Vec3;

/// Virtual added-mass coefficient C in m_v = C ρ0 V w (see the module docs).
pub const ADDED_MASS_COEFFICIENT: f32 = 0.5;

/// m/s a prop driven by the water may move faster than the fastest water of the last
/// frame (the limiter in `Props::step`): a body cannot be dragged faster than the flow
/// that drags it, and a light one is thrown at most about as fast as the splash.
pub const OVERTAKE_MARGIN: f32 = 0.5;

/// k = m_v / m for a body of `mass` and `volume` with `wetted` share in water of density
/// `rest_density`, with the coefficient `c` (normally [`ADDED_MASS_COEFFICIENT`]).
pub fn virtual_mass_ratio(c: f32, rest_density: f32, volume: f32, mass: f32, wetted: f32) -> f32 {
    if mass <= 0.0 {
        return 0.0;
    }
    (c * rest_density * volume * wetted.clamp(0.0, 1.0) / mass).max(0.0)
}

/// The force (or torque) to give rapier this frame, for ratio `k`, from the fluid's and
/// the one applied last frame (module docs).
pub fn applied(k: f32, fluid: Vec3, last_applied: Vec3) -> Vec3 {
    (fluid + k * last_applied) / (1.0 + k)
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: Vec3 = Vec3::new(0.0, -9.81, 0.0);

    /// The model problem of the module docs: a body of mass `m` in water whose force is
    /// buoyancy plus the added-mass reaction −m_a a to the last acceleration. Returns the
    /// distance of the acceleration from its fixed point after `n` frames from a kick.
    fn iterate(m: f32, m_added: f32, c: f32, n: usize) -> f32 {
        let volume = 1e-3;
        let k = virtual_mass_ratio(c, 1000.0, volume, m, 1.0);
        let buoyancy = -1000.0 * volume * G;
        let mut a = Vec3::new(0.0, 1.0, 0.0); // a disturbance
        let mut f_applied = m * (a - G);
        for _ in 0..n {
            let fluid = -m_added * a + buoyancy;
            f_applied = applied(k, fluid, f_applied);
            a = f_applied / m + G;
        }
        let steady = (buoyancy + m * G) / (m + m_added);
        (a - steady).length()
    }

    #[test]
    fn without_virtual_mass_a_light_body_diverges_and_with_it_it_settles() {
        let m_a = 0.5; // ½ ρ0 V for V = 1 l
        // A body of 0.1 ρ0 V: m_a/m = 5, the lagged scheme blows up.
        assert!(iterate(0.1, m_a, 0.0, 20) > 1e6);
        // With C = ½ it settles, and so do heavier and much lighter ones, also when the
        // true added mass is 40 % higher than assumed (a cube).
        for m in [0.01, 0.1, 0.5, 2.0, 20.0] {
            for true_ma in [m_a, 1.4 * m_a] {
                let r = iterate(m, true_ma, ADDED_MASS_COEFFICIENT, 80);
                assert!(r < 1e-3, "m = {m}, m_a = {true_ma}: residual {r}");
            }
        }
    }

    #[test]
    fn steady_forces_pass_and_dry_bodies_are_not_filtered() {
        let k = virtual_mass_ratio(ADDED_MASS_COEFFICIENT, 1000.0, 1e-3, 0.5, 0.5);
        assert!((k - 0.5).abs() < 1e-6);
        let f = Vec3::new(0.3, 4.9, -0.1);
        assert!((applied(k, f, f) - f).length() < 1e-6);
        // Out of the water: wetted 0, k 0, the fluid's force as it is.
        let k0 = virtual_mass_ratio(0.5, 1000.0, 1e-3, 0.5, 0.0);
        assert_eq!(k0, 0.0);
        assert_eq!(applied(k0, f, Vec3::ZERO), f);
    }
}
