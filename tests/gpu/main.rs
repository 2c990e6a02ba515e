//! GPU tests: they render for real on whatever adapter caustic picks
//! (lavapipe in CI; `CAUSTIC_ADAPTER` chooses another). One binary, so one
//! device is shared, and a lock runs one render at a time.

mod adaptive;
mod cis565;
mod common;
mod denoise;
mod environment;
mod furnace;
mod instancing;
mod integrators;
mod lights;
mod materials;
mod models;
mod one_sided;
mod reference;
mod robustness;
mod sampling;
mod traversal;
