//! The ranges the renderer relies on, checked on the format-agnostic scene
//! after every loader (native, CIS 565, glTF, OBJ, PLY, HDR/EXR pixels), so
//! no format can hand the BVH builder or the kernels a number they cannot
//! use: geometry and the camera stay where f32 arithmetic (squares and
//! cross products included) is finite, colours are reflectances in [0, 1],
//! radiances are bounded so that the film's sums of squares stay finite.
//!
//! `check` refuses what cannot render; `emptiness_warnings` names what would
//! merely render black.

use super::{Bsdf, Camera, Environment, Material, Scene, Shape};
use anyhow::{Result, bail};
use glam::{DMat4, DVec3, Vec3};

/// Largest coordinate (world units) of geometry, lights and the camera:
/// its square and products of two such stay far inside f32's range.
pub const MAX_COORDINATE: f64 = 1e15;
/// The farthest two points in range are apart (a camera's focus distance).
pub const MAX_FOCUS_DISTANCE: f64 = 4e15;
/// Largest emitted radiance, light intensity or environment texel: the
/// film sums squares of samples, which must stay finite over millions of
/// samples weighted by 1 / pdf.
pub const MAX_RADIANCE: f32 = 1e10;

/// Refuses a scene the renderer cannot render faithfully; the message names
/// the element (material, shape, light, camera, environment) and the value.
pub fn check(scene: &Scene) -> Result<()> {
    check_camera(&scene.camera, "camera")?;
    for (i, named) in scene.cameras.iter().enumerate() {
        check_camera(&named.camera, &format!("camera {i} (`{}`)", named.name))?;
    }
    for (i, m) in scene.materials.iter().enumerate() {
        check_material(m).map_err(|e| anyhow::anyhow!("materials[{i}]: {e:#}"))?;
    }
    for (i, shape) in scene.shapes.iter().enumerate() {
        check_shape(shape, scene.materials.len())
            .map_err(|e| anyhow::anyhow!("shapes[{i}]: {e:#}"))?;
    }
    for (i, light) in scene.lights.iter().enumerate() {
        let at = format!("lights[{i}] (`{}`)", light.name);
        coordinate(light.position, &format!("{at}: position"))?;
        radiance(light.intensity, &format!("{at}: intensity"))?;
        if !light.direction.is_finite() {
            bail!("{at}: direction is not finite");
        }
    }
    check_environment(&scene.environment)
}

fn coordinate(p: DVec3, what: &str) -> Result<()> {
    if !(p.is_finite() && p.abs().max_element() <= MAX_COORDINATE) {
        bail!("{what} {p} is outside the renderable range of +-{MAX_COORDINATE:e}");
    }
    Ok(())
}

fn radiance(c: Vec3, what: &str) -> Result<()> {
    if !(c.is_finite() && c.min_element() >= 0.0 && c.max_element() <= MAX_RADIANCE) {
        bail!("{what} {c} must be finite, non-negative and at most {MAX_RADIANCE:e}");
    }
    Ok(())
}

fn reflectance(c: Vec3, what: &str) -> Result<()> {
    if !(c.is_finite() && c.min_element() >= 0.0 && c.max_element() <= 1.0) {
        bail!(
            "{what} must be in [0, 1], got {c} (a surface reflects at most the light it receives)"
        );
    }
    Ok(())
}

pub(super) fn check_camera(c: &Camera, at: &str) -> Result<()> {
    coordinate(c.position, &format!("{at}: position"))?;
    if !(c.forward.is_finite() && c.forward.length() > 0.0) {
        bail!("{at}: the view direction is not defined (look_at equals position?)");
    }
    if !(c.up.is_finite() && c.up.length() > 0.0) {
        bail!("{at}: `up` {} must be a non-zero finite vector", c.up);
    }
    // Parallel up and forward leave the image's roll undefined (black).
    let sine = c.forward.normalize().cross(c.up.normalize()).length();
    if !(sine > 1e-6) {
        bail!(
            "{at}: `up` {} is parallel to the view direction {}, so the image's orientation is undefined",
            c.up,
            c.forward
        );
    }
    if !(c.vfov_degrees > 0.0 && c.vfov_degrees < 180.0) {
        bail!(
            "{at}: the field of view must be in (0, 180) degrees, got {}",
            c.vfov_degrees
        );
    }
    if !(c.aperture_radius >= 0.0 && c.aperture_radius <= MAX_COORDINATE) {
        bail!(
            "{at}: the aperture radius must be finite and non-negative, got {}",
            c.aperture_radius
        );
    }
    if c.aperture_radius > 0.0
        && !(c.focus_distance > 0.0 && c.focus_distance <= MAX_FOCUS_DISTANCE)
    {
        bail!(
            "{at}: the focus distance must be positive and finite, got {}",
            c.focus_distance
        );
    }
    Ok(())
}

/// Colours, scalars and emission of one material.
pub fn check_material(m: &Material) -> Result<()> {
    let at = format!("material `{}`", m.name);
    let attenuation = match &m.bsdf {
        Bsdf::Dielectric { attenuation, .. } => Some(attenuation),
        Bsdf::GltfPbr(p) => p.volume.as_ref(),
        _ => None,
    };
    if let Some(a) = attenuation {
        reflectance(a.color, &format!("{at}: attenuation_color"))?;
        if !(a.distance > 0.0) {
            bail!(
                "{at}: attenuation_distance must be above 0, got {}",
                a.distance
            );
        }
    }
    match &m.bsdf {
        Bsdf::Diffuse { albedo } => reflectance(*albedo, &format!("{at}: albedo"))?,
        Bsdf::Mirror { tint } => reflectance(*tint, &format!("{at}: tint"))?,
        Bsdf::MirrorSchlick { f0 } => reflectance(*f0, &format!("{at}: f0"))?,
        Bsdf::Dielectric { ior, tint, .. } => {
            reflectance(*tint, &format!("{at}: tint"))?;
            if !(ior.is_finite() && *ior > 0.0) {
                bail!("{at}: ior must be positive and finite, got {ior}");
            }
        }
        Bsdf::GltfPbr(p) => {
            reflectance(p.base_color, &format!("{at}: base colour"))?;
            let scalars = [
                ("metallic", p.metallic),
                ("roughness", p.roughness),
                ("specular", p.specular),
                ("transmission", p.transmission),
            ];
            for (name, v) in scalars {
                if !(0.0..=1.0).contains(&v) {
                    bail!("{at}: {name} must be in [0, 1], got {v}");
                }
            }
            if !(p.ior >= 1.0 && p.ior.is_finite()) {
                bail!("{at}: ior must be at least 1 and finite, got {}", p.ior);
            }
            radiance(p.specular_color, &format!("{at}: specular colour"))?;
            if let Some((_, scale)) = p.normal_texture
                && !scale.is_finite()
            {
                bail!("{at}: the normal texture's scale is not finite");
            }
        }
    }
    radiance(m.emission, &format!("{at}: emission"))?;
    if !(m.coverage.factor.is_finite()) {
        bail!("{at}: alpha is not finite");
    }
    Ok(())
}

fn check_transform(m: &DMat4) -> Result<()> {
    let det = m.determinant();
    if !(m.is_finite() && det.abs() > 0.0 && det.is_finite()) {
        bail!("the transform must be finite and invertible");
    }
    Ok(())
}

fn check_shape(shape: &Shape, materials: usize) -> Result<()> {
    if shape.material() >= materials {
        bail!("names material {} of {materials}", shape.material());
    }
    match shape {
        Shape::Sphere {
            object_to_world, ..
        } => {
            check_transform(object_to_world)?;
            let (lo, hi) = super::sphere_bounds(object_to_world);
            coordinate(lo, "sphere bounds")?;
            coordinate(hi, "sphere bounds")?;
        }
        Shape::Mesh {
            mesh,
            object_to_world,
            ..
        } => {
            check_transform(object_to_world)?;
            let vertices = mesh.positions.len();
            for (v, p) in mesh.positions.iter().enumerate() {
                coordinate(
                    object_to_world.transform_point3(*p),
                    &format!("vertex {v}: position"),
                )?;
            }
            if let Some(t) = mesh
                .triangles
                .iter()
                .find(|t| t.iter().any(|&i| i as usize >= vertices))
            {
                bail!("triangle {t:?} indexes past the mesh's {vertices} vertices");
            }
            if let Some(normals) = &mesh.normals
                && let Some(v) = normals.iter().position(|n| !n.is_finite())
            {
                bail!("vertex {v}: the normal is not finite");
            }
            for uvs in mesh.uvs.iter().flatten() {
                if let Some(v) = uvs.iter().position(|uv| !uv.is_finite()) {
                    bail!("vertex {v}: the texture coordinate is not finite");
                }
            }
        }
    }
    Ok(())
}

fn check_environment(environment: &Environment) -> Result<()> {
    match environment {
        Environment::None => Ok(()),
        Environment::Constant(c) => radiance(*c, "environment: colour"),
        Environment::Map(map) => {
            if !(map.intensity.is_finite()
                && map.intensity >= 0.0
                && map.rotation_degrees.is_finite())
            {
                bail!("environment: intensity must be finite and non-negative, rotation finite");
            }
            for (i, t) in map.texels.iter().enumerate() {
                let c = Vec3::from(*t) * map.intensity;
                if !(c.is_finite() && c.min_element() >= 0.0 && c.max_element() <= MAX_RADIANCE) {
                    let (x, y) = (i as u32 % map.width, i as u32 / map.width);
                    bail!(
                        "environment: pixel ({x}, {y}) is {c} after the intensity; radiance must be finite, non-negative and at most {MAX_RADIANCE:e}"
                    );
                }
            }
            Ok(())
        }
    }
}

/// What would make the image black without being an error: no light at
/// all (`env_override`: the renderer was given an environment), or no
/// geometry in the camera's view for an image of `aspect` (width / height).
pub fn emptiness_warnings(
    scene: &Scene,
    (width, height): (u32, u32),
    env_override: Option<Vec3>,
) -> Vec<super::Warning> {
    let aspect = width as f64 / height as f64;
    let empty = |message: String| super::Warning::new(super::WarningKind::RendersEmpty, message);
    let mut warnings = Vec::new();
    let environment_lit = match (env_override, &scene.environment) {
        (Some(c), _) => c.max_element() > 0.0,
        (None, Environment::None) => false,
        (None, Environment::Constant(c)) => c.max_element() > 0.0,
        (None, Environment::Map(m)) => {
            m.intensity > 0.0 && m.texels.iter().any(|t| t.iter().any(|&c| c > 0.0))
        }
    };
    let used_emitter = scene.shapes.iter().any(|s| {
        let m = &scene.materials[s.material()];
        m.emission.max_element() > 0.0
    });
    let punctual = scene.lights.iter().any(|l| l.intensity.max_element() > 0.0);
    if !(environment_lit || used_emitter || punctual) {
        warnings.push(empty(
            "the scene has no light: no emitting surface, no punctual light and no environment, so it renders black"
                .to_string(),
        ));
    }
    match scene.bounds() {
        None => warnings.push(empty("the scene has no geometry".to_string())),
        Some((lo, hi)) if !box_in_view(&scene.camera, aspect, lo, hi) => warnings.push(empty(format!(
            "no geometry is in the camera's view (the scene's bounds {lo} to {hi} are outside it)"
        ))),
        Some((lo, hi)) => {
            if let Some(pixels) = pixels_spanned(&scene.camera, height, lo, hi)
                && pixels < MIN_PIXELS_SPANNED.min(height as f64 * 0.5)
            {
                warnings.push(empty(format!(
                    "the scene's geometry spans about {pixels:.2} pixels of the {height}-pixel-high image (bounds {lo} to {hi}): it renders as a speck; check the objects' scale or the camera's distance"
                )));
            }
        }
    }
    warnings
}

/// Fewer pixels than this across the whole scene (or than half the image's
/// height, for images a few pixels high) is a speck, not a render.
const MIN_PIXELS_SPANNED: f64 = 2.0;

/// Roughly how many pixels the bounds' enclosing sphere spans vertically,
/// seen from the camera; None with the camera inside it.
fn pixels_spanned(c: &Camera, height: u32, lo: DVec3, hi: DVec3) -> Option<f64> {
    let radius = (hi - lo).length() * 0.5;
    let distance = ((lo + hi) * 0.5 - c.position).dot(c.forward.normalize());
    if distance <= radius {
        return None;
    }
    let tan_v = (c.vfov_degrees.to_radians() * 0.5).tan();
    Some(radius / distance / tan_v * height as f64)
}

/// Whether the box may intersect the view frustum: false only when all its
/// corners lie outside one of the frustum's four side planes or behind the
/// camera (conservative: true for boxes that only touch a corner).
fn box_in_view(c: &Camera, aspect: f64, lo: DVec3, hi: DVec3) -> bool {
    let f = c.forward.normalize();
    let right = f.cross(c.up).normalize();
    let up = right.cross(f);
    let tan_v = (c.vfov_degrees.to_radians() * 0.5).tan();
    let tan_h = tan_v * aspect;
    // Inward normals of the side planes through the camera, and the image plane.
    let planes = [
        f,
        f * tan_h + right,
        f * tan_h - right,
        f * tan_v + up,
        f * tan_v - up,
    ];
    // A thin lens sees from anywhere on its aperture: widen by its radius.
    let slack = c.aperture_radius;
    planes.iter().all(|n| {
        let n = n.normalize();
        super::shapes::box_corners(lo, hi)
            .iter()
            .any(|corner| (*corner - c.position).dot(n) >= -slack)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{DEFAULT_SCENE, load_scene_from_str};

    fn default_scene() -> Scene {
        load_scene_from_str(DEFAULT_SCENE, std::path::Path::new("."))
            .unwrap()
            .0
    }

    #[test]
    fn the_default_scene_passes_and_is_lit_and_in_view() {
        let scene = default_scene();
        check(&scene).unwrap();
        assert!(emptiness_warnings(&scene, (512, 512), None).is_empty());
    }

    #[test]
    fn looking_away_from_everything_is_warned_about() {
        let mut scene = default_scene();
        scene.camera.forward = -scene.camera.forward;
        let w = emptiness_warnings(&scene, (512, 512), None);
        assert!(
            w.iter()
                .any(|w| w.message.contains("no geometry is in the camera's view")),
            "{w:?}"
        );
        // Looking sideways out of a wide image still sees the box.
        let mut sideways = default_scene();
        sideways.camera.forward = DVec3::new(1.0, 0.0, -0.2);
        let narrow = emptiness_warnings(&sideways, (5, 500), None);
        assert!(
            narrow.iter().any(|w| w.message.contains("view")),
            "{narrow:?}"
        );
    }

    #[test]
    fn a_scene_that_spans_a_pixel_is_warned_about() {
        let mut scene = default_scene();
        let speck = |s: &Scene| {
            emptiness_warnings(s, (512, 512), None)
                .iter()
                .any(|w| w.message.contains("renders as a speck"))
        };
        assert!(!speck(&scene));
        // As far off as a student's SCALE of 0.02 on a model already at
        // 0.01 makes it small: 1/5000 of its size, seen from where it was.
        let forward = scene.camera.forward.normalize();
        scene.camera.position -= forward * 3.4 * 5000.0;
        assert!(
            speck(&scene),
            "{:?}",
            emptiness_warnings(&scene, (512, 512), None)
        );
    }

    #[test]
    fn a_scene_without_light_is_warned_about_unless_an_environment_is_given() {
        let mut scene = default_scene();
        for m in &mut scene.materials {
            m.emission = Vec3::ZERO;
        }
        let w = emptiness_warnings(&scene, (512, 512), None);
        assert!(w.iter().any(|w| w.message.contains("no light")), "{w:?}");
        assert!(emptiness_warnings(&scene, (512, 512), Some(Vec3::ONE)).is_empty());
    }

    #[test]
    fn out_of_range_numbers_are_refused_naming_the_element() {
        let err = |scene: &Scene| format!("{:#}", check(scene).unwrap_err());
        let mut s = default_scene();
        s.camera.position.x = 1e39;
        assert!(err(&s).contains("camera: position"), "{}", err(&s));
        let mut s = default_scene();
        s.camera.up = s.camera.forward * 2.0;
        assert!(err(&s).contains("parallel"), "{}", err(&s));
        let mut s = default_scene();
        s.materials[0].emission = Vec3::splat(3e38);
        assert!(err(&s).contains("emission"), "{}", err(&s));
        let mut s = default_scene();
        s.materials[0].bsdf = Bsdf::Diffuse {
            albedo: Vec3::splat(5.0),
        };
        assert!(err(&s).contains("albedo"), "{}", err(&s));
        let mut s = default_scene();
        let sphere = s
            .shapes
            .iter_mut()
            .find(|sh| matches!(sh, Shape::Sphere { .. }))
            .unwrap();
        if let Shape::Sphere {
            object_to_world, ..
        } = sphere
        {
            *object_to_world = DMat4::from_translation(DVec3::splat(1e300));
        }
        assert!(err(&s).contains("sphere bounds"), "{}", err(&s));
    }
}
