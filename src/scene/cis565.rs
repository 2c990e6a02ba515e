//! The CIS 565 (UPenn GPU programming) path-tracer JSON format, with the base
//! code's semantics; docs/scene-format.md lists where they surprise:
//! - `FOVY` is a half-angle: the base code computes `tan(FOVY)` for the half
//!   height of the image plane, so the full vertical field of view is 2 FOVY.
//! - `cube` is the unit cube [-0.5, 0.5]^3 and `sphere` has radius 0.5.
//! - Transforms are T * Rx * Ry * Rz * S with `ROTAT` in degrees (z first).
//! - `DEPTH` counts path segments; caustic's max depth counts scattering
//!   events, so max_depth = DEPTH - 1.
//! - `Emitting` radiance is `RGB * EMITTANCE`.

use super::shapes::{trs_degrees, unit_cube};
use super::{
    Bsdf, Camera, Environment, Material, Scene, SceneSettings, Shape, Warning, WarningKind,
};
use anyhow::{Context, Result, bail};
use glam::{DMat4, DVec3, Vec3};
use serde_json::{Map, Value};

/// True when the JSON looks like a CIS 565 scene (its three upper-case sections).
pub fn parse(root: &Value) -> Result<Scene> {
    let mut warnings = Vec::new();
    let materials_json = object(root, "Materials", "")?;
    let mut names = Vec::new();
    let mut materials = Vec::new();
    for (name, def) in materials_json {
        let at = format!("Materials.{name}");
        materials.push(material(name, def, &at, &mut warnings)?);
        names.push(name.clone());
    }

    let cam = object(root, "Camera", "")?;
    let at = |k: &str| format!("Camera.{k}");
    let res = int_array::<2>(cam, "RES", "Camera")?;
    if res.iter().any(|&r| r == 0 || r > 16384) {
        bail!("{}: resolution must be 1..=16384, got {res:?}", at("RES"));
    }
    let fovy = number(cam, "FOVY", "Camera")?;
    if !(fovy > 0.0 && fovy < 90.0) {
        bail!(
            "{}: must be in (0, 90) degrees (a half-angle), got {fovy}",
            at("FOVY")
        );
    }
    let iterations = optional_int(cam, "ITERATIONS", "Camera")?;
    let depth = optional_int(cam, "DEPTH", "Camera")?;
    if depth == Some(0) {
        bail!("{}: must be at least 1", at("DEPTH"));
    }
    let eye = vec3(cam, "EYE", "Camera")?;
    let look_at = vec3(cam, "LOOKAT", "Camera")?;
    let up = vec3(cam, "UP", "Camera")?;
    if (look_at - eye).length() == 0.0 {
        bail!("{}: must differ from Camera.EYE", at("LOOKAT"));
    }
    let camera = Camera::look_at(eye, look_at, up, 2.0 * fovy);

    let objects = root
        .get("Objects")
        .and_then(Value::as_array)
        .context("Objects: expected an array")?;
    let mut shapes = Vec::new();
    for (i, obj) in objects.iter().enumerate() {
        let at = format!("Objects[{i}]");
        let obj = obj
            .as_object()
            .with_context(|| format!("{at}: expected an object"))?;
        let kind = string(obj, "TYPE", &at)?;
        let mat_name = string(obj, "MATERIAL", &at)?;
        let material = names.iter().position(|n| n == mat_name).with_context(|| {
            format!(
                "{at}.MATERIAL: unknown material `{mat_name}` (defined: {})",
                names.join(", ")
            )
        })?;
        let m = trs_degrees(
            vec3(obj, "TRANS", &at)?,
            vec3(obj, "ROTAT", &at)?,
            vec3(obj, "SCALE", &at)?,
        );
        let det = m.determinant();
        if !(det.abs() > 0.0 && det.is_finite()) {
            bail!("{at}.SCALE: the transform is singular");
        }
        match kind {
            "cube" => shapes.push(Shape::placed(unit_cube(), m, material)),
            // The base code's sphere has radius 0.5; ours is the unit sphere.
            "sphere" => shapes.push(Shape::Sphere {
                object_to_world: m * DMat4::from_scale(DVec3::splat(0.5)),
                material,
            }),
            other => bail!("{at}.TYPE: unknown object type `{other}` (expected cube or sphere)"),
        }
    }

    Ok(Scene {
        camera,
        settings: SceneSettings {
            width: Some(res[0]),
            height: Some(res[1]),
            spp: iterations,
            max_depth: depth.map(|d| d - 1),
        },
        materials,
        shapes,
        environment: Environment::None,
        textures: Vec::new(),
        warnings,
        cameras: Vec::new(),
        auto_camera: false,
        lights: Vec::new(),
    })
}

fn material(name: &str, def: &Value, at: &str, warnings: &mut Vec<Warning>) -> Result<Material> {
    let def = def
        .as_object()
        .with_context(|| format!("{at}: expected an object"))?;
    let kind = string(def, "TYPE", at)?;
    let rgb = vec3(def, "RGB", at)?.as_vec3();
    let mut emission = Vec3::ZERO;
    let bsdf = match kind {
        "Diffuse" => Bsdf::Diffuse { albedo: rgb },
        "Emitting" => {
            emission = rgb * number(def, "EMITTANCE", at)? as f32;
            Bsdf::Diffuse { albedo: Vec3::ZERO }
        }
        "Specular" => {
            if let Some(r) = def.get("ROUGHNESS").and_then(Value::as_f64)
                && r > 0.0
            {
                warnings.push(Warning::new(
                    WarningKind::Approximated,
                    format!("{at}: ROUGHNESS {r} is rendered as a perfect mirror (rough specular comes with the PBR materials)"),
                ));
            }
            let tint = match def.get("SPECRGB") {
                Some(_) => vec3(def, "SPECRGB", at)?.as_vec3(),
                None => rgb,
            };
            Bsdf::Mirror { tint }
        }
        "Refractive" | "Transmissive" => {
            let ior = number(def, "IOR", at)? as f32;
            if !(ior >= 1.0) {
                bail!("{at}.IOR: must be at least 1, got {ior}");
            }
            Bsdf::Dielectric {
                ior,
                tint: rgb,
                attenuation: super::Attenuation::NONE,
            }
        }
        other => bail!(
            "{at}.TYPE: unknown material type `{other}` (expected Diffuse, Emitting, Specular, Refractive or Transmissive)"
        ),
    };
    let m = Material::new(name, bsdf, emission);
    super::validate::check_material(&m).with_context(|| at.to_owned())?;
    Ok(m)
}

fn object<'a>(v: &'a Value, key: &str, at: &str) -> Result<&'a Map<String, Value>> {
    v.get(key)
        .and_then(Value::as_object)
        .with_context(|| format!("{}{key}: expected an object", prefix(at)))
}

fn prefix(at: &str) -> String {
    if at.is_empty() {
        String::new()
    } else {
        format!("{at}.")
    }
}

fn string<'a>(m: &'a Map<String, Value>, key: &str, at: &str) -> Result<&'a str> {
    m.get(key)
        .and_then(Value::as_str)
        .with_context(|| format!("{}{key}: expected a string", prefix(at)))
}

fn number(m: &Map<String, Value>, key: &str, at: &str) -> Result<f64> {
    let v = m
        .get(key)
        .and_then(Value::as_f64)
        .with_context(|| format!("{}{key}: expected a number", prefix(at)))?;
    if !v.is_finite() {
        bail!("{}{key}: must be finite", prefix(at));
    }
    Ok(v)
}

fn optional_int(m: &Map<String, Value>, key: &str, at: &str) -> Result<Option<u32>> {
    match m.get(key) {
        None => Ok(None),
        Some(v) => v
            .as_u64()
            .and_then(|x| u32::try_from(x).ok())
            .map(Some)
            .with_context(|| format!("{}{key}: expected a non-negative integer", prefix(at))),
    }
}

fn int_array<const N: usize>(m: &Map<String, Value>, key: &str, at: &str) -> Result<[u32; N]> {
    let err = || format!("{}{key}: expected {N} non-negative integers", prefix(at));
    let a = m.get(key).and_then(Value::as_array).with_context(err)?;
    if a.len() != N {
        bail!(err());
    }
    let mut out = [0u32; N];
    for (o, v) in out.iter_mut().zip(a) {
        *o = v
            .as_u64()
            .and_then(|x| u32::try_from(x).ok())
            .with_context(err)?;
    }
    Ok(out)
}

fn vec3(m: &Map<String, Value>, key: &str, at: &str) -> Result<DVec3> {
    let err = || format!("{}{key}: expected 3 finite numbers", prefix(at));
    let a = m.get(key).and_then(Value::as_array).with_context(err)?;
    if a.len() != 3 {
        bail!(err());
    }
    let v: Vec<f64> = a.iter().filter_map(Value::as_f64).collect();
    if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
        bail!(err());
    }
    Ok(DVec3::new(v[0], v[1], v[2]))
}
