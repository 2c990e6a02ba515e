//! caustic's image and its compose deployment, built and run for real on
//! this machine's Docker engine (issue 40). scripts/test.sh makes the base
//! images (scripts/docker/base-images.sh) and builds the Dockerfile as
//! `caustic` before these run; without an engine or the image they fail.

#[allow(dead_code)]
#[path = "../service/support.rs"]
mod support;

mod compose;
mod docker;
mod image;
mod k8s;
