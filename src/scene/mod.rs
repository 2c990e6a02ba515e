//! The format-agnostic scene: what every loader produces and the GPU scene is
//! built from. It knows nothing of wgpu. Geometry is kept in world space in f64
//! so that `layout` can rebase it to the camera before converting to f32.

pub mod assets;
pub mod budget;
mod camera_spec;
pub(crate) mod cis565;
pub use camera_spec::{CameraChoice, CameraSpec};
mod environment;
mod framing;
pub use environment::EnvironmentMap;
pub(crate) mod gltf;
mod load;
mod mesh_scene;
pub(crate) mod native;
pub(crate) mod obj;
pub(crate) mod ply;
mod shapes;
pub use shapes::sphere_bounds;
mod studio;
mod tangents;
mod variant;
pub use variant::MaterialVariant;
pub mod validate;
mod warning;
pub use warning::{Warning, WarningKind};

pub use load::{
    SceneFormat, load_scene, load_scene_from_bytes, load_scene_from_str, load_scene_rooted,
    load_scene_within,
};

pub use studio::{Lighting, studio_environment};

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
// A scene holds a handful of these: boxing the glTF BRDF's parameters would
// buy nothing.
#[allow(clippy::large_enum_variant)]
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
    /// The surface bounds a solid whose inside absorbs by `attenuation`.
    Dielectric {
        ior: f32,
        tint: Vec3,
        attenuation: Attenuation,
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
    /// KHR_materials_transmission's factor: the share of the diffuse base
    /// replaced by thin-walled transmission (the specular lobe mirrored
    /// through the surface, tinted by the base colour; no bending).
    pub transmission: f32,
    /// Linear; R multiplies `transmission`.
    pub transmission_texture: Option<TextureRef>,
    /// KHR_materials_volume (thickness > 0): the surface bounds a solid of
    /// index `ior`, so transmission refracts (rough refraction by Walter et
    /// al. 2007) and the inside absorbs. None: thin-walled.
    pub volume: Option<Attenuation>,
    /// sRGB; multiplies `base_color` (and the vertex colours).
    pub base_color_texture: Option<TextureRef>,
    /// Linear; B multiplies `metallic`, G `roughness`.
    pub metallic_roughness_texture: Option<TextureRef>,
    /// Tangent-space normal map and its scale.
    pub normal_texture: Option<(TextureRef, f32)>,
    /// KHR_materials_specular's textures: A multiplies `specular`, and the
    /// sRGB RGB `specular_color`.
    pub specular_texture: Option<TextureRef>,
    pub specular_color_texture: Option<TextureRef>,
    /// KHR_materials_clearcoat: a smooth-to-rough dielectric layer on top.
    pub clearcoat: Option<Clearcoat>,
}

impl GltfPbr {
    /// The BRDF of these factors, untextured: an opaque dielectric layer of
    /// weight 1 and white colour, no transmission, no coat.
    pub fn untextured(base_color: Vec3, metallic: f32, roughness: f32, ior: f32) -> Self {
        GltfPbr {
            base_color,
            metallic,
            roughness,
            ior,
            specular: 1.0,
            specular_color: Vec3::ONE,
            transmission: 0.0,
            transmission_texture: None,
            volume: None,
            base_color_texture: None,
            metallic_roughness_texture: None,
            normal_texture: None,
            specular_texture: None,
            specular_color_texture: None,
            clearcoat: None,
        }
    }
}

/// A clear coat (KHR_materials_clearcoat): a GGX dielectric layer of index
/// 1.5 over the material, weighted by `factor` times the coat's Fresnel at
/// the view, with its own roughness and normal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Clearcoat {
    pub factor: f32,
    /// Perceptual roughness.
    pub roughness: f32,
    /// Linear; R multiplies `factor`.
    pub texture: Option<TextureRef>,
    /// Linear; G multiplies `roughness`.
    pub roughness_texture: Option<TextureRef>,
    /// Tangent-space normal map of the coat and its scale (without one the
    /// coat follows the geometry's normal, not the base's normal map).
    pub normal_texture: Option<(TextureRef, f32)>,
}

/// Beer-Lambert absorption inside a solid (KHR_materials_volume): light
/// that travels `distance` (world units) keeps the fraction `color`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Attenuation {
    pub color: Vec3,
    pub distance: f32,
}

impl Attenuation {
    /// A clear medium.
    pub const NONE: Attenuation = Attenuation {
        color: Vec3::ONE,
        distance: f32::INFINITY,
    };

    /// The absorption coefficient per world unit, -ln(color) / distance;
    /// a black colour absorbs everything within a millionth of `distance`.
    pub fn coefficient(&self) -> Vec3 {
        if !(self.distance < f32::INFINITY) {
            return Vec3::ZERO;
        }
        let ln = |c: f32| -(c.clamp(1e-6, 1.0)).ln();
        Vec3::new(ln(self.color.x), ln(self.color.y), ln(self.color.z)) / self.distance
    }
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

impl Texture {
    /// The mean of its texels as linear RGB (sRGB-decoded): what an emission
    /// texture scales its light's power by.
    pub fn mean_linear(&self) -> Vec3 {
        let sum = self.texels.iter().fold(Vec3::ZERO, |sum, p| {
            sum + Vec3::new(
                srgb_to_linear(p[0]),
                srgb_to_linear(p[1]),
                srgb_to_linear(p[2]),
            )
        });
        sum / self.texels.len().max(1) as f32
    }
}

fn srgb_to_linear(c: u8) -> f32 {
    let x = c as f32 / 255.0;
    if x <= 0.04045 {
        x / 12.92
    } else {
        ((x + 0.055) / 1.055).powf(2.4)
    }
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
    /// The vertex colours (COLOR_0) multiply `emission` too: an unlit glTF
    /// surface's emission is its base colour, which they tint.
    pub emission_vertex_colored: bool,
    pub coverage: Coverage,
    /// Seen from behind, a single-sided surface is not there (glTF's
    /// back-face culling); transmissive materials keep both sides.
    pub double_sided: bool,
}

impl Material {
    /// An opaque, double-sided material.
    pub fn new(name: impl Into<String>, bsdf: Bsdf, emission: Vec3) -> Self {
        Material {
            name: name.into(),
            bsdf,
            emission,
            emission_texture: None,
            emission_vertex_colored: false,
            coverage: Coverage::OPAQUE,
            double_sided: true,
        }
    }
}

/// How much of a surface is there (glTF alphaMode): its alpha is `factor`
/// times the alpha of `texture` (the base colour texture) and of COLOR_0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Coverage {
    pub mode: AlphaMode,
    pub factor: f32,
    pub texture: Option<TextureRef>,
}

impl Coverage {
    pub const OPAQUE: Coverage = Coverage {
        mode: AlphaMode::Opaque,
        factor: 1.0,
        texture: None,
    };
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum AlphaMode {
    Opaque,
    /// There where alpha >= cutoff, absent elsewhere (tested by every ray).
    Mask {
        cutoff: f32,
    },
    /// Partly there: each ray finds it with probability alpha (stochastic
    /// transparency, unbiased for any blend order).
    Blend,
}

/// Triangle geometry in its own (object) space. Shapes place it; shapes that
/// share one `Arc<Mesh>` are instances of the same geometry, which the GPU
/// layout stores once (src/layout/instances.rs).
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    pub positions: Vec<DVec3>,
    /// Per-vertex shading normals, if the source had them.
    pub normals: Option<Vec<DVec3>>,
    pub triangles: Vec<[u32; 3]>,
    /// TEXCOORD_0 and TEXCOORD_1 per vertex.
    pub uvs: [Option<Vec<glam::Vec2>>; 2],
    /// COLOR_0 per vertex (linear RGBA), multiplying the base colour.
    pub colors: Option<Vec<glam::Vec4>>,
    /// Tangent per vertex for normal maps: xyz along increasing u, w = +-1
    /// the handedness, bitangent = cross(normal, tangent) * w (glTF's TANGENT,
    /// or MikkTSpace's, src/scene/tangents.rs).
    pub tangents: Option<Vec<glam::Vec4>>,
}

impl Mesh {
    /// The mesh with every position (and normal) mapped by `m`; winding is
    /// flipped under a mirroring map so the front side stays where it was
    /// (the glTF rule: a negative determinant reverses the winding).
    pub fn transformed(&self, m: &DMat4) -> Mesh {
        let mut out = self.clone();
        for p in &mut out.positions {
            *p = m.transform_point3(*p);
        }
        if let Some(normals) = &mut out.normals {
            let n = m.inverse().transpose();
            for v in normals.iter_mut() {
                *v = n.transform_vector3(*v).normalize_or_zero();
            }
        }
        let mirrored = m.determinant() < 0.0;
        if let Some(tangents) = &mut out.tangents {
            // A mirror flips the bitangent that cross(n, t) rebuilds.
            let sign = if mirrored { -1.0 } else { 1.0 };
            for t in tangents.iter_mut() {
                let v = m
                    .transform_vector3(t.truncate().as_dvec3())
                    .normalize_or_zero();
                *t = v.as_vec3().extend(t.w * sign);
            }
        }
        if mirrored {
            for t in &mut out.triangles {
                t.swap(1, 2);
            }
        }
        out
    }
}

#[derive(Clone, Debug)]
pub enum Shape {
    /// The unit sphere placed by `object_to_world` (ellipsoids allowed).
    Sphere {
        object_to_world: DMat4,
        material: usize,
    },
    /// `mesh` placed by `object_to_world`, in one material.
    Mesh {
        mesh: std::sync::Arc<Mesh>,
        object_to_world: DMat4,
        material: usize,
    },
}

impl Shape {
    /// A mesh already in world space.
    pub fn mesh(mesh: Mesh, material: usize) -> Shape {
        Shape::placed(mesh, DMat4::IDENTITY, material)
    }

    pub fn placed(mesh: Mesh, object_to_world: DMat4, material: usize) -> Shape {
        Shape::Mesh {
            mesh: std::sync::Arc::new(mesh),
            object_to_world,
            material,
        }
    }

    pub fn material(&self) -> usize {
        match self {
            Shape::Sphere { material, .. } | Shape::Mesh { material, .. } => *material,
        }
    }

    pub fn set_material(&mut self, to: usize) {
        match self {
            Shape::Sphere { material, .. } | Shape::Mesh { material, .. } => *material = to,
        }
    }
}

/// A light of zero size (KHR_lights_punctual): reached only by next-event
/// estimation, never by a ray.
#[derive(Clone, Debug, PartialEq)]
pub struct PunctualLight {
    pub name: String,
    pub kind: PunctualKind,
    pub position: DVec3,
    /// Unit direction the light shines along (spot and directional).
    pub direction: DVec3,
    /// Colour times intensity: radiant intensity (point, spot; candela in
    /// glTF, where emission is in nits) or irradiance (directional; lux).
    pub intensity: Vec3,
    /// Distance where a point or spot light's falloff window reaches zero.
    pub range: Option<f64>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PunctualKind {
    Point,
    /// Full intensity inside `inner_cone`, none outside `outer_cone` (radians
    /// from the axis).
    Spot {
        inner_cone: f64,
        outer_cone: f64,
    },
    Directional,
}

impl PunctualLight {
    /// The light moved by the affine map `m` (directions renormalised).
    pub fn transformed(&self, m: &DMat4) -> PunctualLight {
        PunctualLight {
            position: m.transform_point3(self.position),
            direction: m.transform_vector3(self.direction).normalize(),
            ..self.clone()
        }
    }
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
    pub lights: Vec<PunctualLight>,
    pub environment: Environment,
    pub textures: Vec<Texture>,
    /// What the loader approximated, skipped or did not use.
    pub warnings: Vec<Warning>,
    /// Every camera the file defines, in its order (glTF: scene traversal
    /// order); `camera` is the first, or a framing of the bounds without one.
    pub cameras: Vec<NamedCamera>,
    /// The file has no camera: `camera` frames the bounds from this side
    /// (toward the camera, src/scene/framing.rs), and `frame_for_aspect`
    /// frames them again for the image's aspect.
    pub auto_camera: Option<DVec3>,
    /// What lights it (`studio` and `both`: the studio environment is
    /// `environment`); glTF's loader chooses by measurement (src/scene/studio.rs).
    pub lighting: Lighting,
    /// The material variants the file offers (KHR_materials_variants);
    /// the shapes hold the default materials until `select_variant`.
    pub variants: Vec<MaterialVariant>,
}

/// A camera's note as the warning it becomes once the camera is chosen.
pub(crate) fn camera_note(note: String) -> Warning {
    Warning::new(WarningKind::Approximated, note)
}

#[derive(Clone, Debug, PartialEq)]
pub struct NamedCamera {
    pub name: String,
    pub camera: Camera,
    /// What rendering through it approximates (a warning once chosen).
    pub note: Option<String>,
}

impl Scene {
    /// Renders through the file's camera `which` (its index or its name),
    /// or through a camera written out.
    pub fn select_camera(&mut self, which: &CameraChoice) -> anyhow::Result<()> {
        let found = match which {
            CameraChoice::Spec(spec) => {
                self.camera = spec.to_camera()?;
                self.auto_camera = None;
                return Ok(());
            }
            CameraChoice::Index(i) => self.cameras.get(*i),
            CameraChoice::Name(name) => self.cameras.iter().find(|c| &c.name == name),
        };
        match found {
            Some(c) => {
                self.camera = c.camera.clone();
                self.auto_camera = None;
                let notes: Vec<String> =
                    self.cameras.iter().filter_map(|c| c.note.clone()).collect();
                self.warnings.retain(|w| !notes.contains(&w.message));
                self.warnings.extend(c.note.clone().map(camera_note));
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

    /// Frames the bounds for an image of `aspect` (width / height) when the
    /// file has no camera of its own (src/scene/framing.rs).
    pub fn frame_for_aspect(&mut self, aspect: f64) {
        if let Some(side) = self.auto_camera {
            self.camera = framing::frame(self, side, aspect);
        }
    }

    /// Drops the warnings of `kind` (what the command's options made moot).
    pub fn forget_warnings(&mut self, kind: WarningKind) {
        self.warnings.retain(|w| w.kind != kind);
    }

    /// Triangles as rendered: an instanced mesh counts once per placement.
    pub fn triangle_count(&self) -> usize {
        self.shapes
            .iter()
            .map(|s| match s {
                Shape::Mesh { mesh, .. } => mesh.triangles.len(),
                Shape::Sphere { .. } => 0,
            })
            .sum()
    }

    /// Triangles stored: a mesh shared by several shapes counts once.
    /// Whether some mesh is placed more than once (instancing could share it).
    pub fn has_shared_meshes(&self) -> bool {
        let mut seen = std::collections::HashSet::new();
        self.shapes.iter().any(|s| match s {
            Shape::Mesh { mesh, .. } => !seen.insert(std::sync::Arc::as_ptr(mesh)),
            _ => false,
        })
    }

    pub fn stored_triangle_count(&self) -> usize {
        let mut seen = std::collections::HashSet::new();
        self.shapes
            .iter()
            .map(|s| match s {
                Shape::Mesh { mesh, .. } if seen.insert(std::sync::Arc::as_ptr(mesh)) => {
                    mesh.triangles.len()
                }
                _ => 0,
            })
            .sum()
    }

    /// Bytes of its geometry (each shared mesh once) and decoded images.
    pub fn memory_bytes(&self) -> u64 {
        let mut seen = std::collections::HashSet::new();
        let meshes: usize = self
            .shapes
            .iter()
            .map(|s| match s {
                Shape::Mesh { mesh, .. } if seen.insert(std::sync::Arc::as_ptr(mesh)) => {
                    let v = mesh.positions.len();
                    v * 24
                        + mesh.normals.as_ref().map_or(0, |_| v * 24)
                        + mesh.uvs.iter().flatten().count() * v * 8
                        + mesh.colors.as_ref().map_or(0, |_| v * 16)
                        + mesh.tangents.as_ref().map_or(0, |_| v * 16)
                        + mesh.triangles.len() * 12
                }
                _ => std::mem::size_of::<Shape>(),
            })
            .sum();
        let textures: usize = self.textures.iter().map(|t| t.texels.len() * 4).sum();
        let environment = match &self.environment {
            Environment::Map(m) => m.texels.len() * 12,
            _ => 0,
        };
        (meshes + textures + environment) as u64
    }

    /// World-space bounds of all geometry, or None for an empty scene.
    pub fn bounds(&self) -> Option<(DVec3, DVec3)> {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for shape in &self.shapes {
            match shape {
                Shape::Mesh {
                    mesh,
                    object_to_world,
                    ..
                } => {
                    for p in &mesh.positions {
                        let p = object_to_world.transform_point3(*p);
                        lo = lo.min(p);
                        hi = hi.max(p);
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
        for light in &mut out.lights {
            light.position += offset;
        }
        for shape in &mut out.shapes {
            match shape {
                Shape::Mesh {
                    object_to_world, ..
                }
                | Shape::Sphere {
                    object_to_world, ..
                } => *object_to_world = t * *object_to_world,
            }
        }
        out
    }
}
