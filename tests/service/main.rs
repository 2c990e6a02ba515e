//! The render service's promises to its clients (issue 18): strict input,
//! bounded resources, and no accepted work lost across restarts and
//! crashes. Renders on lavapipe in CI.

mod bounds;
mod camera;
mod devices;
mod disk;
mod durability;
mod look;
mod memory;
mod soak;
mod strict_input;
mod support;
