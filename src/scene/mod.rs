//! The format-agnostic scene: what every loader produces and the GPU scene is
//! built from. It knows nothing of wgpu. Geometry is kept in world space in f64
//! so that `gpu::layout` can rebase it to the camera before converting to f32.

pub mod assets;
mod cis565;
mod environment;
pub use environment::EnvironmentMap;
mod gltf;
mod load;
mod native;
mod obj;
mod ply;
mod shapes;
pub use shapes::sphere_bounds;

pub use load::{SceneFormat, load_scene, load_scene_from_bytes, load_scene_from_str};

/// The scene rendered when none is given (scenes/cornell_box.json).
pub const DEFAULT_SCENE: &str = include_str!("../../scenes/cornell_box.json");

use glam::{DMat4, DVec3, Vec3};

/// A camera looking from `position` along `forward`, with `up` fixing the roll.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    pub position: DVec3,
    pub forward: DVec3,
    pub up: DVec3,
    /// Full vertical field of view, degrees.
    pub vfov_degrees: f64,
    /// Thin-lens aperture radius in scene units; 0 is a pinhole.
    pub aperture_radius: f64,
    /// Distance along `forward` of the plane in focus (thin lens only).
    pub focus_distance: f64,
}

impl Camera {
    pub fn look_at(position: DVec3, target: DVec3, up: DVec3, vfov_degrees: f64) -> Self {
        Camera {
            position,
            forward: (target - position).normalize(),
            up,
            vfov_degrees,
            aperture_radius: 0.0,
            focus_distance: (target - position).length(),
        }
    }
}

/// How a surface scatters light. Any material may also emit.
#[derive(Clone, Debug, PartialEq)]
pub enum Bsdf {
    Diffuse {
        albedo: Vec3,
    },
    /// Perfect mirror whose reflectance is `tint` at every angle.
    Mirror {
        tint: Vec3,
    },
    /// Perfect mirror with Schlick Fresnel from normal-incidence reflectance `f0`.
    MirrorSchlick {
        f0: Vec3,
    },
    /// Smooth dielectric with exact Fresnel; `tint` multiplies both lobes.
    Dielectric {
        ior: f32,
        tint: Vec3,
    },
    /// The glTF 2.0 metallic-roughness BRDF (GGX specular over Lambert).
    GltfPbr(GltfPbr),
}

/// Parameters of the glTF metallic-roughness BRDF, with KHR_materials_ior
/// and KHR_materials_specular.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GltfPbr {
    pub base_color: Vec3,
    pub metallic: f32,
    /// Perceptual roughness (GGX alpha is its square).
    pub roughness: f32,
    pub ior: f32,
    /// Weight of the dielectric specular layer (specularFactor).
    pub specular: f32,
    pub specular_color: Vec3,
    /// sRGB; multiplies `base_color` (and the vertex colours).
    pub base_color_texture: Option<TextureRef>,
    /// Linear; B multiplies `metallic`, G `roughness`.
    pub metallic_roughness_texture: Option<TextureRef>,
    /// Tangent-space normal map and its scale.
    pub normal_texture: Option<(TextureRef, f32)>,
}

/// An RGBA8 image as stored in the file (colour space is the slot's).
#[derive(Clone, Debug, PartialEq)]
pub struct Texture {
    pub name: String,
    pub width: u32,
    pub height: u32,
    pub texels: std::sync::Arc<Vec<[u8; 4]>>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wrap {
    Repeat,
    Clamp,
    Mirror,
}

/// A material slot's use of a texture: which UV set, the KHR_texture_transform
/// affine map (row-major 2x3, applied to the UV), and the sampler's wrap modes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TextureRef {
    pub texture: usize,
    pub tex_coord: u32,
    pub transform: [f32; 6],
    pub wrap: [Wrap; 2],
}

impl TextureRef {
    pub const IDENTITY: [f32; 6] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
}

#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    pub name: String,
    pub bsdf: Bsdf,
    /// Emitted radiance, towards the front side (counter-clockwise winding,
    /// sphere outside) only.
    pub emission: Vec3,
    /// sRGB; multiplies `emission`.
    pub emission_texture: Option<TextureRef>,
}

/// A triangle mesh in world space.
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    pub positions: Vec<DVec3>,
    /// Per-vertex shading normals, if the source had them.
    pub normals: Option<Vec<DVec3>>,
    pub triangles: Vec<[u32; 3]>,
    pub material: usize,
    /// TEXCOORD_0 and TEXCOORD_1 per vertex.
    pub uvs: [Option<Vec<glam::Vec2>>; 2],
    /// COLOR_0 per vertex (linear RGBA), multiplying the base colour.
    pub colors: Option<Vec<glam::Vec4>>,
}

#[derive(Clone, Debug)]
pub enum Shape {
    /// The unit sphere placed by `object_to_world` (ellipsoids allowed).
    Sphere {
        object_to_world: DMat4,
        material: usize,
    },
    Mesh(Mesh),
}

#[derive(Clone, Debug, PartialEq)]
pub enum Environment {
    None,
    Constant(Vec3),
    Map(EnvironmentMap),
}

/// Render settings a scene file may carry; the CLI overrides them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SceneSettings {
    pub width: Option<u32>,
    pub height: Option<u32>,
    pub spp: Option<u32>,
    pub max_depth: Option<u32>,
}

#[derive(Clone, Debug)]
pub struct Scene {
    pub camera: Camera,
    pub settings: SceneSettings,
    pub materials: Vec<Material>,
    pub shapes: Vec<Shape>,
    pub environment: Environment,
    pub textures: Vec<Texture>,
    /// What the loader approximated or skipped, one sentence each.
    pub warnings: Vec<String>,
    /// Every camera the file defines, in its order (glTF: scene traversal
    /// order); `camera` is the first, or a framing of the bounds without one.
    pub cameras: Vec<NamedCamera>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct NamedCamera {
    pub name: String,
    pub camera: Camera,
    /// What rendering through it approximates (a warning once chosen).
    pub note: Option<String>,
}

impl Scene {
    /// Renders through the file's camera `which`: its index or its name.
    pub fn select_camera(&mut self, which: &str) -> anyhow::Result<()> {
        let found = match which.parse::<usize>() {
            Ok(i) => self.cameras.get(i),
            Err(_) => self.cameras.iter().find(|c| c.name == which),
        };
        match found {
            Some(c) => {
                self.camera = c.camera.clone();
                let notes: Vec<String> =
                    self.cameras.iter().filter_map(|c| c.note.clone()).collect();
                self.warnings.retain(|w| !notes.contains(w));
                self.warnings.extend(c.note.clone());
                Ok(())
            }
            None if self.cameras.is_empty() => {
                anyhow::bail!("camera `{which}`: the scene defines no cameras to choose from")
            }
            None => {
                let list: Vec<String> = self
                    .cameras
                    .iter()
                    .enumerate()
                    .map(|(i, c)| format!("{i}: `{}`", c.name))
                    .collect();
                anyhow::bail!(
                    "camera `{which}`: no such camera (the scene has {})",
                    list.join(", ")
                )
            }
        }
    }

    pub fn triangle_count(&self) -> usize {
        self.shapes
            .iter()
            .map(|s| match s {
                Shape::Mesh(m) => m.triangles.len(),
                Shape::Sphere { .. } => 0,
            })
            .sum()
    }

    /// World-space bounds of all geometry, or None for an empty scene.
    pub fn bounds(&self) -> Option<(DVec3, DVec3)> {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for shape in &self.shapes {
            match shape {
                Shape::Mesh(m) => {
                    for p in &m.positions {
                        lo = lo.min(*p);
                        hi = hi.max(*p);
                    }
                }
                Shape::Sphere {
                    object_to_world, ..
                } => {
                    let (a, b) = shapes::sphere_bounds(object_to_world);
                    lo = lo.min(a);
                    hi = hi.max(b);
                }
            }
        }
        (lo.x <= hi.x).then_some((lo, hi))
    }

    /// The same scene moved rigidly by `offset`, camera included.
    pub fn translated(&self, offset: DVec3) -> Scene {
        let mut out = self.clone();
        out.camera.position += offset;
        let t = DMat4::from_translation(offset);
        for shape in &mut out.shapes {
            match shape {
                Shape::Mesh(m) => m.positions.iter_mut().for_each(|p| *p += offset),
                Shape::Sphere {
                    object_to_world, ..
                } => *object_to_world = t * *object_to_world,
            }
        }
        out
    }
}
