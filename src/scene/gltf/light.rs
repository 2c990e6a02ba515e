//! KHR_lights_punctual lights placed by their nodes.

use crate::scene::{PunctualKind, PunctualLight, Warning, WarningKind};
use glam::{DMat4, DVec3, Vec3};

/// A KHR_lights_punctual light placed by its node (lights shine down their
/// local -Z), or None (with a warning) for one that cannot emit.
pub(super) fn punctual_light(
    light: &gltf::khr_lights_punctual::Light,
    world: &DMat4,
    warnings: &mut Vec<Warning>,
) -> Option<PunctualLight> {
    use gltf::khr_lights_punctual::Kind;
    let name = light
        .name()
        .map_or_else(|| format!("light {}", light.index()), str::to_owned);
    let intensity = Vec3::from(light.color()) * light.intensity();
    if !intensity.is_finite() || intensity.min_element() < 0.0 {
        warnings.push(Warning::new(
            WarningKind::Skipped,
            format!("light `{name}`: negative or non-finite intensity, skipped"),
        ));
        return None;
    }
    let kind = match light.kind() {
        Kind::Point => PunctualKind::Point,
        Kind::Directional => PunctualKind::Directional,
        Kind::Spot {
            inner_cone_angle,
            outer_cone_angle,
        } => {
            let outer = (outer_cone_angle as f64).clamp(1e-6, std::f64::consts::FRAC_PI_2);
            PunctualKind::Spot {
                inner_cone: (inner_cone_angle as f64).clamp(0.0, outer),
                outer_cone: outer,
            }
        }
    };
    let range = light.range().map(|r| r as f64).filter(|r| *r > 0.0);
    let direction = world.transform_vector3(-DVec3::Z).normalize();
    if !direction.is_finite() {
        warnings.push(Warning::new(
            WarningKind::Skipped,
            format!("light `{name}`: its node's transform is singular, skipped"),
        ));
        return None;
    }
    // The node's scale moves the light but, per the extension, changes
    // neither its range nor its intensity.
    Some(PunctualLight {
        name,
        kind,
        position: world.transform_point3(DVec3::ZERO),
        direction,
        intensity,
        range,
    })
}
