//! The light a model gets when its file brings too little of its own: a
//! studio environment (Poly Haven's studio_small_03, CC0, shipped in
//! scenes/), as glTF viewers light a model. Which lighting a glTF scene gets
//! is decided by measurement: the power its emissive surfaces send out
//! against the power the studio brings onto the model's bounds.

use super::{Environment, EnvironmentMap, Scene, Shape, Warning, WarningKind};
use glam::DVec3;
use std::sync::OnceLock;

/// What lights a scene.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    serde::Deserialize,
    serde::Serialize,
    clap::ValueEnum,
    utoipa::ToSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Lighting {
    /// The file's own: its environment, lights and emissive surfaces.
    #[default]
    Scene,
    /// The studio environment in place of the file's environment and
    /// punctual lights (emissive surfaces still glow: they are materials).
    Studio,
    /// The studio environment added to the file's lights.
    Both,
}

/// Mean radiance of the studio environment over the sphere (luminance): a
/// white diffuse surface under it is about this bright.
pub const STUDIO_MEAN_RADIANCE: f64 = 1.0;

/// Emissive surfaces lighting the model themselves: at least this share of
/// the power the studio would bring. The Cornell box of scenes/ sends out
/// more than that and emissive labels (TransmissionTest) far less; the tests
/// below and in tests/gltf_models.rs hold the figures.
const SELF_LIT_SHARE: f64 = 0.05;

const STUDIO_HDR: &[u8] = include_bytes!("../../scenes/studio_small_03_1k.hdr");

/// The map turned about +y so that its key softbox (73% of its light, 11
/// degrees off -x toward +z as shipped) lights a glTF model's front from
/// its left and above, where a photographer puts it: the automatic camera
/// looks along -z.
const STUDIO_ROTATION_DEGREES: f32 = -34.0;

/// The room around the softboxes, as a share of the map's mean: the walls
/// (a dark photo studio as shipped, where metals would mirror black) and a
/// brighter floor, so that a model stands out from the background and on
/// a ground of another shade.
const WALL_FILL: f32 = 0.5;
const FLOOR_FILL: f32 = 0.8;

/// The studio environment map, decoded once, the room's fill added, scaled
/// to `STUDIO_MEAN_RADIANCE`.
pub fn studio_environment() -> EnvironmentMap {
    static MAP: OnceLock<EnvironmentMap> = OnceLock::new();
    MAP.get_or_init(|| {
        let mut map = EnvironmentMap::decode(STUDIO_HDR, "the studio environment")
            .expect("the embedded studio HDRI decodes");
        let mean = mean_luminance(&map) as f32;
        let (width, height) = (map.width, map.height);
        let texels: Vec<[f32; 3]> = map
            .texels
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let below_horizon = (i as u32 / width) >= height / 2;
                let fill = mean * if below_horizon { FLOOR_FILL } else { WALL_FILL };
                t.map(|c| c + fill)
            })
            .collect();
        map.texels = std::sync::Arc::new(texels);
        map.intensity = (STUDIO_MEAN_RADIANCE / mean_luminance(&map)) as f32;
        map.rotation_degrees = STUDIO_ROTATION_DEGREES;
        map
    })
    .clone()
}

fn luminance([r, g, b]: [f64; 3]) -> f64 {
    0.2126 * r + 0.7152 * g + 0.0722 * b
}

/// Luminance averaged over the sphere (rows weighted by their solid angle).
fn mean_luminance(map: &EnvironmentMap) -> f64 {
    let (mut sum, mut weight) = (0.0, 0.0);
    for y in 0..map.height {
        let theta = std::f64::consts::PI * (y as f64 + 0.5) / map.height as f64;
        let w = theta.sin();
        for x in 0..map.width {
            sum += w * luminance(map.texels[(y * map.width + x) as usize].map(f64::from));
            weight += w;
        }
    }
    sum / weight
}

/// The power the scene's emissive surfaces send out (luminance, emitting
/// from their front side as Lambertian emitters: pi x radiance x area), an
/// emission texture counted at its mean.
pub fn emitted_power(scene: &Scene) -> f64 {
    // Only the emission textures of emissive materials are read, once each.
    let mut texture_mean: std::collections::HashMap<usize, f64> = Default::default();
    let mut power = 0.0;
    for shape in &scene.shapes {
        let m = &scene.materials[shape.material()];
        let factor = luminance(m.emission.to_array().map(f64::from));
        if factor <= 0.0 {
            continue;
        }
        let radiance = factor
            * m.emission_texture.as_ref().map_or(1.0, |t| {
                *texture_mean.entry(t.texture).or_insert_with(|| {
                    luminance(
                        scene.textures[t.texture]
                            .mean_linear()
                            .to_array()
                            .map(f64::from),
                    )
                })
            });
        let area = match shape {
            Shape::Mesh {
                mesh,
                object_to_world,
                ..
            } => mesh
                .triangles
                .iter()
                .map(|t| {
                    let p = t.map(|i| object_to_world.transform_point3(mesh.positions[i as usize]));
                    0.5 * (p[1] - p[0]).cross(p[2] - p[0]).length()
                })
                .sum::<f64>(),
            // An ellipsoid's area, within 1.1%, from its axes' lengths.
            Shape::Sphere {
                object_to_world, ..
            } => {
                let [a, b, c] = [DVec3::X, DVec3::Y, DVec3::Z]
                    .map(|v| object_to_world.transform_vector3(v).length());
                let p = 1.6075;
                4.0 * std::f64::consts::PI
                    * (((a * b).powf(p) + (a * c).powf(p) + (b * c).powf(p)) / 3.0).powf(1.0 / p)
            }
        };
        power += std::f64::consts::PI * radiance * area;
    }
    power
}

/// The power the studio brings onto the scene's bounds (irradiance pi x
/// mean radiance over the box's surface).
pub fn studio_power(scene: &Scene) -> f64 {
    let Some((lo, hi)) = scene.bounds() else {
        return 0.0;
    };
    let d = (hi - lo).max(DVec3::splat(1e-9));
    let area = 2.0 * (d.x * d.y + d.y * d.z + d.x * d.z);
    std::f64::consts::PI * STUDIO_MEAN_RADIANCE * area
}

/// The lighting a glTF scene (which carries no environment) gets, and why.
pub fn choose(scene: &Scene) -> (Lighting, String) {
    if !scene.lights.is_empty() {
        return (
            Lighting::Scene,
            "lit by the file's punctual lights (lighting: scene; `studio` or `both` brings the studio environment)".into(),
        );
    }
    let emitted = emitted_power(scene);
    if emitted <= 0.0 {
        return (
            Lighting::Studio,
            "the file has no lights or emissive surfaces: lit by the studio environment (lighting: studio)".into(),
        );
    }
    let share = emitted / studio_power(scene).max(f64::MIN_POSITIVE);
    if share >= SELF_LIT_SHARE {
        (
            Lighting::Scene,
            format!(
                "lit by its emissive surfaces alone: they send out {:.0}% of the light the studio environment would bring (lighting: scene; `both` adds the studio)",
                share * 100.0
            ),
        )
    } else {
        (
            Lighting::Both,
            format!(
                "the file's emissive surfaces send out only {:.1}% of the light the studio environment brings: lit by the studio as well (lighting: both; `scene` renders them alone)",
                share * 100.0
            ),
        )
    }
}

impl Scene {
    /// Lights a glTF scene as `choose` measures it, with the warning that
    /// says which and why (in place of an earlier one).
    pub(crate) fn choose_lighting(&mut self) {
        let (lighting, why) = choose(self);
        self.set_lighting(lighting);
        self.forget_warnings(WarningKind::DefaultLighting);
        self.warnings
            .push(Warning::new(WarningKind::DefaultLighting, why));
    }

    /// Lights the scene as `lighting` says. The studio replaces what the
    /// file's environment was; `scene` after the studio (a glTF default)
    /// leaves the file's own, which for glTF is none.
    pub fn set_lighting(&mut self, lighting: Lighting) {
        if lighting == self.lighting {
            return;
        }
        match lighting {
            Lighting::Scene => self.environment = Environment::None,
            Lighting::Studio | Lighting::Both => {
                self.environment = Environment::Map(studio_environment())
            }
        }
        if lighting == Lighting::Studio {
            self.lights.clear();
        }
        self.lighting = lighting;
        // The loader's note on its choice no longer holds.
        self.forget_warnings(WarningKind::DefaultLighting);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{
        DEFAULT_SCENE, PunctualKind, PunctualLight, Texture, TextureRef, Wrap, load_scene_from_str,
    };
    use glam::Vec3;

    fn cornell_box() -> Scene {
        load_scene_from_str(DEFAULT_SCENE, std::path::Path::new("."))
            .unwrap()
            .0
    }

    fn scale_emission(scene: &mut Scene, factor: f32) {
        for m in &mut scene.materials {
            m.emission *= factor;
        }
    }

    #[test]
    fn the_studio_is_scaled_to_its_mean_and_has_a_key_light_and_a_darker_ground() {
        let map = studio_environment();
        let mean = mean_luminance(&map) * map.intensity as f64;
        assert!((mean - STUDIO_MEAN_RADIANCE).abs() < 1e-4, "{mean}");
        // The median over a band of rows: the room, not the softboxes.
        let median = |range: std::ops::Range<u32>| -> f64 {
            let mut texels: Vec<f64> = range
                .flat_map(|y| (0..map.width).map(move |x| (y, x)))
                .map(|(y, x)| luminance(map.texels[(y * map.width + x) as usize].map(f64::from)))
                .collect();
            texels.sort_by(f64::total_cmp);
            texels[texels.len() / 2]
        };
        let h = map.height;
        let (wall, floor) = (median(h * 3 / 8..h / 2), median(h / 2..h * 5 / 8));
        assert!(wall > 0.2, "the walls are black: {wall}");
        assert!(
            floor > 1.3 * wall,
            "the floor is the background's shade: {floor} {wall}"
        );
        let sky = median(0..h / 2);
        let (brightest, at) = map
            .texels
            .iter()
            .enumerate()
            .map(|(i, t)| (luminance(t.map(f64::from)), i))
            .fold((0.0, 0), |a, b| if b.0 > a.0 { b } else { a });
        assert!(
            brightest > 20.0 * sky,
            "no key light: {brightest} against {sky}"
        );
        // Turned, the key light is in front of the model (+z), left and above.
        let (x, y) = (at as u32 % map.width, at as u32 / map.width);
        let key = map.uv_to_direction(
            (x as f32 + 0.5) / map.width as f32,
            (y as f32 + 0.5) / map.height as f32,
        );
        assert!(
            key.z > 0.4 && key.x < -0.4 && key.y > 0.2,
            "the key light is at {key}"
        );
    }

    #[test]
    fn a_cornell_box_lights_itself_and_faint_or_missing_emitters_get_the_studio() {
        let mut scene = cornell_box();
        let (lighting, why) = choose(&scene);
        assert_eq!(lighting, Lighting::Scene, "{why}");
        // A light a twentieth as strong is an emissive detail.
        scale_emission(&mut scene, 0.05);
        let (lighting, why) = choose(&scene);
        assert_eq!(lighting, Lighting::Both, "{why}");
        scale_emission(&mut scene, 0.0);
        assert_eq!(choose(&scene).0, Lighting::Studio);
        // Punctual lights are the author's lighting.
        scene.lights.push(PunctualLight {
            name: "key".into(),
            kind: PunctualKind::Point,
            position: DVec3::new(0.0, 1.5, 0.0),
            direction: DVec3::NEG_Y,
            intensity: Vec3::ONE,
            range: None,
        });
        assert_eq!(choose(&scene).0, Lighting::Scene);
    }

    #[test]
    fn an_emission_texture_counts_at_its_mean() {
        let mut scene = cornell_box();
        let bright = emitted_power(&scene);
        // The light's material behind a texture black but for one texel in 64.
        let mut texels = vec![[0u8, 0, 0, 255]; 64];
        texels[0] = [255; 4];
        scene.textures.push(Texture {
            name: "labels".into(),
            width: 8,
            height: 8,
            texels: std::sync::Arc::new(texels),
        });
        for m in &mut scene.materials {
            m.emission_texture = Some(TextureRef {
                texture: 0,
                tex_coord: 0,
                transform: TextureRef::IDENTITY,
                wrap: [Wrap::Repeat; 2],
            });
        }
        let dim = emitted_power(&scene);
        assert!((dim / bright - 1.0 / 64.0).abs() < 1e-9, "{dim} {bright}");
        assert_eq!(choose(&scene).0, Lighting::Both);
    }

    #[test]
    fn a_setting_replaces_the_choice() {
        let mut scene = cornell_box();
        scene.set_lighting(Lighting::Studio);
        assert!(matches!(scene.environment, Environment::Map(_)));
        assert_eq!(scene.lighting, Lighting::Studio);
        scene.set_lighting(Lighting::Scene);
        assert!(matches!(scene.environment, Environment::None));
    }
}
