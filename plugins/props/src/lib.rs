//! Noctiluca rigid props: rapier3d bodies that float, sink and stir the water.
//!
//! A scene lists props (`[[props.prop]]`: a parry shape, density or mass, pose, and a kind:
//! dynamic, kinematic on a keyframed path, or following the camera's hand). Each prop is a
//! rapier body colliding with the others and the tank, and a set of boundary particles in
//! the water (the tank walls' model, `noctiluca_sph::boundary`). The coupling scheme and why
//! it is stable for light props are in [`coupling`].
pub mod coupling;
pub mod path;
mod plugin;
pub mod shape;
mod world;

pub use plugin::{PropsPlugin, PropsSet};
pub use world::{
    DEFAULT_ANGULAR_DAMPING, HandTarget, MAX_RAPIER_STEP, MassSpec, Prop, PropKind, PropSpec,
    Props, PropsConfig,
};

pub mod prelude {
    pub use crate::shape::PropShape;
    pub use crate::{MassSpec, PropKind, PropSpec, Props, PropsConfig, PropsPlugin, PropsSet};
}
