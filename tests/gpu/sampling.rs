//! Chi-square and binomial tests of the shaders' sampling routines, run on
//! the GPU through the probe kernels (src/gpu/probe.rs).

use crate::common::{chi_square, chi_square_p_value, gpu};
use caustic::gpu::probe::{BsdfQuery, Probe};
use caustic::gpu::scene::GpuScene;
use caustic::layout::{self, shaded_material};
use caustic::scene::{Bsdf, Camera, Environment, Material, Mesh, Scene, SceneSettings, Shape};
use glam::{DMat4, DVec3, Vec3};
use std::f64::consts::PI;

/// Each test's own significance level; a correct sampler fails one test in 10^4 runs.
const ALPHA: f64 = 1e-4;

const TRIANGLE: [DVec3; 3] = [
    DVec3::ZERO,
    DVec3::new(2.0, 0.0, 0.0),
    DVec3::new(0.0, 1.0, 0.0),
];
const SPHERE_CENTER: DVec3 = DVec3::new(5.0, 0.0, 0.0);
const SPHERE_RADIUS: f64 = 0.5;

/// A triangle light of area 1 emitting 1 and a sphere light of radius 0.5
/// emitting 2, with the camera (the rebasing origin) at the world origin.
fn light_scene() -> Scene {
    let light = |name: &str, e: f32| {
        Material::new(name, Bsdf::Diffuse { albedo: Vec3::ZERO }, Vec3::splat(e))
    };
    Scene {
        camera: Camera::look_at(DVec3::ZERO, DVec3::NEG_Z, DVec3::Y, 40.0),
        settings: SceneSettings::default(),
        materials: vec![light("triangle", 1.0), light("sphere", 2.0)],
        shapes: vec![
            Shape::mesh(
                Mesh {
                    positions: TRIANGLE.to_vec(),
                    triangles: vec![[0, 1, 2]],
                    ..Default::default()
                },
                0,
            ),
            Shape::Sphere {
                object_to_world: DMat4::from_translation(SPHERE_CENTER)
                    * DMat4::from_scale(DVec3::splat(SPHERE_RADIUS)),
                material: 1,
            },
        ],
        environment: Environment::None,
        textures: Vec::new(),
        warnings: Vec::new(),
        cameras: Vec::new(),
        auto_camera: None,
        lighting: Default::default(),
        variants: Vec::new(),
        lights: Vec::new(),
    }
}

fn assert_fits(name: &str, observed: &[f64], expected: &[f64]) {
    let (stat, dof) = chi_square(observed, expected);
    let p = chi_square_p_value(stat, dof);
    assert!(
        p > ALPHA,
        "{name}: chi-square {stat:.1} with {dof} dof, p = {p:.2e}"
    );
}

#[test]
fn light_sampling_picks_by_power_and_is_uniform_by_area() {
    let ctx = gpu();
    let scene_layout = layout::build(&light_scene()).unwrap();
    let scene = GpuScene::upload(&ctx, &scene_layout).unwrap();
    let probe = Probe::new(&ctx).unwrap();
    let count = 400_000;
    let samples = probe.sample_lights(&ctx, &scene, count, 11).unwrap();

    // Power = luminance * area * pi: 1 * 1 * pi and 2 * (pi r^2 * 4) * pi.
    let power_triangle = PI;
    let power_sphere = 2.0 * 4.0 * PI * SPHERE_RADIUS * SPHERE_RADIUS * PI;
    let pmf_triangle = power_triangle / (power_triangle + power_sphere);
    let n = 8usize;
    // Bins: n x n over the triangle's barycentrics (b1, b2), then n x n over
    // the sphere's (z, phi).
    let mut observed = vec![0.0; 2 * n * n];
    let mut expected = vec![0.0; 2 * n * n];
    for j in 0..n {
        for i in 0..n {
            // Share of the triangle's area in cell (i, j) of the unit square.
            let share = match i + j {
                s if s < n - 1 => 2.0 / (n * n) as f64,
                s if s == n - 1 => 1.0 / (n * n) as f64,
                _ => 0.0,
            };
            expected[j * n + i] = count as f64 * pmf_triangle * share;
            expected[n * n + j * n + i] = count as f64 * (1.0 - pmf_triangle) / (n * n) as f64;
        }
    }
    for s in &samples {
        let p = s.p.as_dvec3();
        let on_sphere = ((p - SPHERE_CENTER).length() - SPHERE_RADIUS).abs() < 1e-4;
        if on_sphere {
            let q = (p - SPHERE_CENTER) / SPHERE_RADIUS;
            let expected_n = q.as_vec3();
            assert!(
                (s.n - expected_n).length() < 1e-3,
                "sphere normal {:?} at {q:?}",
                s.n
            );
            let pdf = (1.0 - pmf_triangle) / (4.0 * PI * SPHERE_RADIUS * SPHERE_RADIUS);
            assert!(
                (s.pdf_area as f64 / pdf - 1.0).abs() < 1e-3,
                "sphere pdf {} vs {pdf}",
                s.pdf_area
            );
            let zi = (((q.z + 1.0) / 2.0 * n as f64) as usize).min(n - 1);
            let phi = q.y.atan2(q.x) + PI;
            let pi = ((phi / (2.0 * PI) * n as f64) as usize).min(n - 1);
            observed[n * n + zi * n + pi] += 1.0;
        } else {
            assert!(p.z.abs() < 1e-5, "triangle sample off its plane: {p:?}");
            assert!((s.n - Vec3::Z).length() < 1e-5, "triangle normal {:?}", s.n);
            assert!(
                (s.pdf_area as f64 / pmf_triangle - 1.0).abs() < 1e-3,
                "triangle pdf {}",
                s.pdf_area
            );
            let (b1, b2) = (p.x / 2.0, p.y);
            assert!(
                b1 >= -1e-6 && b2 >= -1e-6 && b1 + b2 <= 1.0 + 1e-6,
                "outside the triangle: {p:?}"
            );
            let i = ((b1 * n as f64) as usize).min(n - 1);
            let j = ((b2 * n as f64) as usize).min(n - 1);
            // A sample on the diagonal's rounding edge may fall one cell over.
            let cell = if i + j > n - 1 {
                (j * n + n - 1 - j).min(j * n + i)
            } else {
                j * n + i
            };
            observed[cell] += 1.0;
        }
    }
    assert_fits("light sampling", &observed, &expected);
}

#[test]
fn lambertian_sampling_is_cosine_distributed_with_a_matching_pdf() {
    let ctx = gpu();
    let scene = GpuScene::upload(&ctx, &layout::build(&light_scene()).unwrap()).unwrap();
    let probe = Probe::new(&ctx).unwrap();
    let n = Vec3::new(0.3, -0.5, 0.8).normalize();
    let wo = (n + Vec3::new(0.4, 0.1, 0.0)).normalize();
    let albedo = Vec3::new(0.9, 0.5, 0.2);
    let material = shaded_material(&Bsdf::Diffuse { albedo }, Vec3::ZERO);
    let count = 256_000;
    let samples = probe
        .sample_bsdf(
            &ctx,
            &scene,
            &BsdfQuery {
                material,
                wo,
                ng: n,
                ns: n,
            },
            count,
            5,
        )
        .unwrap();
    let t = n.any_orthonormal_vector();
    let b = n.cross(t);
    let bins = 16usize;
    let mut observed = vec![0.0; bins * bins];
    for s in &samples {
        let cos = s.wi.dot(n) as f64;
        assert!(cos > 0.0, "direction below the surface: {:?}", s.wi);
        assert!(
            (s.pdf as f64 / (cos / PI) - 1.0).abs() < 1e-3,
            "pdf {} at cos {cos}",
            s.pdf
        );
        assert!((s.weight - albedo).length() < 1e-4, "weight {:?}", s.weight);
        // cos^2 theta and phi are both uniform under cosine sampling.
        let u = ((cos * cos * bins as f64) as usize).min(bins - 1);
        let phi = (s.wi.dot(b) as f64).atan2(s.wi.dot(t) as f64) + PI;
        let v = ((phi / (2.0 * PI) * bins as f64) as usize).min(bins - 1);
        observed[u * bins + v] += 1.0;
    }
    let expected = vec![count as f64 / (bins * bins) as f64; bins * bins];
    assert_fits("cosine hemisphere", &observed, &expected);
}

fn fresnel_exact(cos_i: f64, eta: f64) -> f64 {
    let sin2_t = (1.0 - cos_i * cos_i) / (eta * eta);
    if sin2_t >= 1.0 {
        return 1.0;
    }
    let cos_t = (1.0 - sin2_t).sqrt();
    let rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    let rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    0.5 * (rp * rp + rs * rs)
}

#[test]
fn dielectric_reflects_with_the_fresnel_probability_and_refracts_by_snell() {
    let ctx = gpu();
    let scene = GpuScene::upload(&ctx, &layout::build(&light_scene()).unwrap()).unwrap();
    let probe = Probe::new(&ctx).unwrap();
    let ior = 1.5f64;
    let material = shaded_material(
        &Bsdf::Dielectric {
            ior: ior as f32,
            tint: Vec3::ONE,
            attenuation: caustic::scene::Attenuation::NONE,
        },
        Vec3::ZERO,
    );
    let ng = Vec3::Z;
    // (cos theta_i, entering): outside at normal, oblique and grazing
    // incidence; inside below the critical angle (cos 0.745) and beyond it.
    let cases: [(f64, bool); 6] = [
        (1.0, true),
        (0.5, true),
        (0.1, true),
        (0.95, false),
        (0.76, false),
        (0.5, false),
    ];
    let count = 100_000u32;
    let per_test = 1.0 - (1.0 - 0.01f64).powf(1.0 / cases.len() as f64);
    let z_limit = caustic::metrics::normal_quantile(1.0 - per_test / 2.0);
    for (k, &(cos_i, entering)) in cases.iter().enumerate() {
        let sin_i = (1.0 - cos_i * cos_i).sqrt();
        let side = if entering { 1.0 } else { -1.0 };
        let wo = Vec3::new(sin_i as f32, 0.0, (side * cos_i) as f32).normalize();
        let eta = if entering { ior } else { 1.0 / ior };
        let f = fresnel_exact(cos_i, eta);
        let samples = probe
            .sample_bsdf(
                &ctx,
                &scene,
                &BsdfQuery {
                    material,
                    wo,
                    ng,
                    ns: ng,
                },
                count,
                100 + k as u32,
            )
            .unwrap();
        let mut reflected = 0u32;
        for s in &samples {
            assert_eq!(s.pdf, f32::MAX, "a delta lobe has the delta pdf marker");
            if (s.wi.z as f64) * side > 0.0 {
                reflected += 1;
                assert!(
                    (s.wi - Vec3::new(-wo.x, -wo.y, wo.z)).length() < 1e-5,
                    "mirror direction {:?}",
                    s.wi
                );
                assert!((s.weight - Vec3::ONE).length() < 1e-5 && s.eta_scale == 1.0);
            } else {
                // Snell: sin_t = sin_i / eta, on the far side, in the plane of incidence.
                let sin_t = (s.wi.x as f64).hypot(s.wi.y as f64);
                assert!(
                    (sin_t - sin_i / eta).abs() < 1e-4,
                    "sin_t {sin_t}, expected {}",
                    sin_i / eta
                );
                assert!(s.wi.x <= 0.0 && s.wi.y.abs() < 1e-5);
                let w = 1.0 / (eta * eta);
                assert!(
                    (s.weight.x as f64 - w).abs() < 1e-4,
                    "refraction weight {:?}, expected {w}",
                    s.weight
                );
                assert!((s.eta_scale as f64 - eta * eta).abs() < 1e-4);
            }
        }
        let n = count as f64;
        if f >= 1.0 {
            assert_eq!(reflected, count, "total internal reflection at cos {cos_i}");
            continue;
        }
        let z = (reflected as f64 - n * f) / (n * f * (1.0 - f)).sqrt();
        assert!(
            z.abs() < z_limit,
            "cos {cos_i} entering {entering}: reflected {reflected} of {count}, Fresnel {f}, z = {z:.2}"
        );
    }
}

/// The glTF BRDF's sampler (GGX visible normals + cosine, mixed by a Fresnel
/// estimate) against its own pdf, integrated per bin from `bsdf_eval`; the
/// samples' weights against f cos / pdf.
#[test]
fn gltf_pbr_sampling_matches_its_pdf_and_weights_match_eval() {
    let ctx = gpu();
    let scene = GpuScene::upload(&ctx, &layout::build(&light_scene()).unwrap()).unwrap();
    let probe = Probe::new(&ctx).unwrap();
    for (k, &(metallic, roughness, transmission, cos_o)) in [
        (0.0f32, 0.5f32, 0.0f32, 0.7f32),
        (0.6, 0.3, 0.0, 0.35),
        (1.0, 0.7, 0.0, 0.9),
        (0.0, 0.4, 1.0, 0.6),
        (0.2, 0.6, 0.5, 0.8),
    ]
    .iter()
    .enumerate()
    {
        let material = gltf_material(Vec3::new(0.8, 0.5, 0.3), metallic, roughness, transmission);
        let query = BsdfQuery {
            material,
            wo: Vec3::new((1.0 - cos_o * cos_o).sqrt(), 0.0, cos_o),
            ng: Vec3::Z,
            ns: Vec3::Z,
        };
        let name = format!(
            "glTF BRDF metallic {metallic} roughness {roughness} transmission {transmission}"
        );
        assert_sampling_fits(&ctx, &scene, &probe, &query, 40 + k as u32, &name);
    }
}

/// Rough refraction through a solid's boundary (Walter et al. 2007 in the
/// glTF BRDF), entering from outside and leaving from inside, where total
/// internal reflection takes part of the sphere.
#[test]
fn rough_dielectric_sampling_matches_its_pdf_on_both_sides() {
    let ctx = gpu();
    let scene = GpuScene::upload(&ctx, &layout::build(&light_scene()).unwrap()).unwrap();
    let probe = Probe::new(&ctx).unwrap();
    for (k, &(roughness, transmission, cos_o, inside)) in [
        (0.3f32, 1.0f32, 0.8f32, false),
        (0.6, 1.0, 0.4, false),
        (0.3, 1.0, 0.8, true),
        (0.5, 1.0, 0.6, true),
        (0.4, 0.6, 0.7, true),
    ]
    .iter()
    .enumerate()
    {
        let mut material = gltf_material(Vec3::new(0.9, 0.8, 0.6), 0.0, roughness, transmission);
        material.volume = 1;
        // wo above the local frame; the stored normal points away from it
        // when the path is inside.
        let ng = if inside { -Vec3::Z } else { Vec3::Z };
        let query = BsdfQuery {
            material,
            wo: Vec3::new((1.0 - cos_o * cos_o).sqrt(), 0.0, cos_o),
            ng,
            ns: ng,
        };
        let name = format!(
            "rough dielectric roughness {roughness} transmission {transmission} cos {cos_o} inside {inside}"
        );
        assert_sampling_fits(&ctx, &scene, &probe, &query, 60 + k as u32, &name);
    }
}

/// Draws BSDF samples for `query` and checks each sample's pdf and weight
/// against `bsdf_eval` at its direction, then the distribution over (cos
/// theta in [-1, 1], phi) bins against the pdf integrated per bin (chi-square).
fn assert_sampling_fits(
    ctx: &caustic::gpu::GpuContext,
    scene: &GpuScene,
    probe: &Probe,
    query: &BsdfQuery,
    seed: u32,
    name: &str,
) {
    let count = 200_000u32;
    let samples = probe.sample_bsdf(ctx, scene, query, count, seed).unwrap();
    // The last bin holds the failed samples.
    let (bins_t, bins_p) = (32usize, 32usize);
    let mut observed = vec![0.0; bins_t * bins_p + 1];
    let valid: Vec<_> = samples.iter().filter(|s| s.pdf > 0.0).collect();
    observed[bins_t * bins_p] = (samples.len() - valid.len()) as f64;
    let transmits = query.material.transmission > 0.0;
    for s in &valid {
        let cos = s.wi.z as f64;
        assert!(
            cos > 0.0 || transmits,
            "{name}: sample below an opaque surface with pdf {}",
            s.pdf
        );
        let t = (((cos + 1.0) * 0.5 * bins_t as f64) as usize).min(bins_t - 1);
        let phi = (s.wi.y as f64).atan2(s.wi.x as f64) + PI;
        let p = ((phi / (2.0 * PI) * bins_p as f64) as usize).min(bins_p - 1);
        observed[t * bins_p + p] += 1.0;
    }
    // Each sample's pdf and weight agree with eval at its direction.
    let some: Vec<Vec3> = valid.iter().take(2000).map(|s| s.wi).collect();
    let evals = probe.eval_bsdf(ctx, scene, query, &some).unwrap();
    for (s, (f_cos, pdf)) in valid.iter().zip(&evals) {
        assert!(
            (s.pdf / pdf - 1.0).abs() < 2e-3,
            "{name}: sample pdf {} vs eval pdf {pdf}",
            s.pdf
        );
        let w = *f_cos / *pdf;
        assert!(
            (s.weight - w).length() <= 2e-3 * w.length().max(1e-3),
            "{name}: weight {:?} vs f cos / pdf {w:?}",
            s.weight
        );
    }
    // Expected counts: the pdf integrated over each bin on a sub-grid.
    let sub = 16usize;
    let mut dirs = Vec::with_capacity(bins_t * bins_p * sub * sub);
    for t in 0..bins_t * sub {
        for p in 0..bins_p * sub {
            let cos = 2.0 * (t as f64 + 0.5) / (bins_t * sub) as f64 - 1.0;
            let phi = (p as f64 + 0.5) / (bins_p * sub) as f64 * 2.0 * PI - PI;
            let sin = (1.0 - cos * cos).sqrt();
            dirs.push(Vec3::new(
                (sin * phi.cos()) as f32,
                (sin * phi.sin()) as f32,
                cos as f32,
            ));
        }
    }
    let pdfs = probe.eval_bsdf(ctx, scene, query, &dirs).unwrap();
    let cell = (2.0 / (bins_t * sub) as f64) * (2.0 * PI / (bins_p * sub) as f64);
    let mut expected = vec![0.0; bins_t * bins_p + 1];
    for (i, (_, pdf)) in pdfs.iter().enumerate() {
        let (t, p) = (i / (bins_p * sub) / sub, (i % (bins_p * sub)) / sub);
        expected[t * bins_p + p] += *pdf as f64 * cell * count as f64;
    }
    let total: f64 = expected.iter().sum();
    expected[bins_t * bins_p] = (count as f64 - total).max(0.0);
    let (observed, expected) = pool_small_bins(&observed, &expected);
    assert_fits(name, &observed, &expected);
}

/// The glTF BRDF with dielectric F0 from ior 1.5, untextured.
fn gltf_material(
    base_color: Vec3,
    metallic: f32,
    roughness: f32,
    transmission: f32,
) -> caustic::layout::GpuShadedMaterial {
    shaded_material(
        &Bsdf::GltfPbr(caustic::scene::GltfPbr {
            transmission,
            ..caustic::scene::GltfPbr::untextured(base_color, metallic, roughness, 1.5)
        }),
        Vec3::ZERO,
    )
}

/// Merges bins expected to hold fewer than 5 samples into one, as chi-square needs.
fn pool_small_bins(observed: &[f64], expected: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let (mut o, mut e) = (Vec::new(), Vec::new());
    let (mut po, mut pe) = (0.0, 0.0);
    for (&a, &b) in observed.iter().zip(expected) {
        if b < 5.0 {
            po += a;
            pe += b;
        } else {
            o.push(a);
            e.push(b);
        }
    }
    if pe >= 5.0 {
        o.push(po);
        e.push(pe);
    } else if let (Some(lo), Some(le)) = (o.last_mut(), e.last_mut()) {
        *lo += po;
        *le += pe;
    }
    (o, e)
}

/// A material's albedo for the view at `cos_o`: the GPU's f * cos summed
/// over a (cos theta, phi) grid of the upper hemisphere, and the same sum of
/// `formula` (f * cos at wi, evaluated here in f64).
fn hemisphere_albedo(
    material: caustic::layout::GpuShadedMaterial,
    cos_o: f64,
    formula: impl Fn(DVec3, DVec3) -> f64,
) -> (f64, f64) {
    let ctx = gpu();
    let scene = GpuScene::upload(&ctx, &layout::build(&light_scene()).unwrap()).unwrap();
    let probe = Probe::new(&ctx).unwrap();
    let wo = DVec3::new((1.0 - cos_o * cos_o).sqrt(), 0.0, cos_o);
    let query = BsdfQuery {
        material,
        wo: wo.as_vec3(),
        ng: Vec3::Z,
        ns: Vec3::Z,
    };
    let (n_t, n_p) = (256usize, 256usize);
    let dirs: Vec<DVec3> = (0..n_t * n_p)
        .map(|i| {
            let cos = ((i / n_p) as f64 + 0.5) / n_t as f64;
            let phi = ((i % n_p) as f64 + 0.5) / n_p as f64 * 2.0 * PI;
            let sin = (1.0 - cos * cos).sqrt();
            DVec3::new(sin * phi.cos(), sin * phi.sin(), cos)
        })
        .collect();
    let cell = (1.0 / n_t as f64) * (2.0 * PI / n_p as f64);
    let gpu_values = probe
        .eval_bsdf(
            &ctx,
            &scene,
            &query,
            &dirs.iter().map(|d| d.as_vec3()).collect::<Vec<_>>(),
        )
        .unwrap();
    let gpu_albedo: f64 = gpu_values.iter().map(|(f, _)| f.x as f64).sum::<f64>() * cell;
    let cpu_albedo: f64 = dirs.iter().map(|&d| formula(wo, d)).sum::<f64>() * cell;
    (gpu_albedo, cpu_albedo)
}

/// GGX D times height-correlated Smith V (the specification's), times
/// cos(wi), for GGX alpha `a`.
fn ggx_specular(a: f64, wo: DVec3, wi: DVec3) -> f64 {
    let h = (wo + wi).normalize();
    let (nv, nl, nh) = (wo.z, wi.z, h.z);
    let d = a * a / (PI * (nh * nh * (a * a - 1.0) + 1.0).powi(2));
    let vis = 0.5
        / (nl * (nv * nv * (1.0 - a * a) + a * a).sqrt()
            + nv * (nl * nl * (1.0 - a * a) + a * a).sqrt());
    d * vis * nl
}

/// The glTF BRDF's albedo against the specification's formula (appendix
/// B: GGX, height-correlated Smith, Schlick; the dielectric's diffuse under
/// 1 - max(F)).
fn albedos(metallic: f32, roughness: f32, cos_o: f64) -> (f64, f64) {
    let base = 1.0f64;
    let material = gltf_material(Vec3::splat(base as f32), metallic, roughness, 0.0);
    let a = (roughness as f64).powi(2);
    hemisphere_albedo(material, cos_o, |wo, wi| {
        let h = (wo + wi).normalize();
        let schlick = (1.0 - wo.dot(h)).powi(5);
        let f_metal = base + (1.0 - base) * schlick;
        let f_dielectric = 0.04 + 0.96 * schlick;
        let spec = ggx_specular(a, wo, wi);
        let metal = f_metal * spec;
        let dielectric = (1.0 - f_dielectric) * base / PI * wi.z + f_dielectric * spec;
        metallic as f64 * metal + (1.0 - metallic as f64) * dielectric
    })
}

/// Per-lobe furnace: a white metal's GGX lobe reflects at most everything,
/// losing more with roughness (single scattering), and the GPU's dielectric
/// mix is the specification's formula (not energy-conserving at grazing
/// angles, where it may exceed 1: no clamping hides that).
#[test]
fn gltf_lobes_integrate_to_the_albedo_the_specification_gives() {
    let mut previous = f64::INFINITY;
    for roughness in [0.3f32, 0.6, 1.0] {
        let (gpu_albedo, cpu_albedo) = albedos(1.0, roughness, 0.7);
        assert!(
            gpu_albedo <= 1.0 + 2e-3,
            "white metal, roughness {roughness}: albedo {gpu_albedo} above 1"
        );
        assert!(
            gpu_albedo < previous,
            "white metal loses more with roughness: {gpu_albedo} at {roughness}"
        );
        assert!(
            (gpu_albedo - cpu_albedo).abs() < 2e-3 * cpu_albedo,
            "white metal, roughness {roughness}: GPU {gpu_albedo}, formula {cpu_albedo}"
        );
        previous = gpu_albedo;
    }
    for (roughness, cos_o) in [(0.4f32, 0.9), (0.8, 0.5), (0.5, 0.1)] {
        let (gpu_albedo, cpu_albedo) = albedos(0.0, roughness, cos_o);
        assert!(
            (gpu_albedo - cpu_albedo).abs() < 2e-3 * cpu_albedo,
            "dielectric, roughness {roughness}, cos {cos_o}: GPU {gpu_albedo}, formula {cpu_albedo}"
        );
    }
}

/// A clear-coated glTF BRDF: `factor` and the coat's perceptual roughness
/// over a dielectric base of colour `base` without its own specular layer.
fn coated(base: f32, factor: f32, coat_roughness: f32) -> caustic::layout::GpuShadedMaterial {
    let mut m = gltf_material(Vec3::splat(base), 0.0, 0.5, 0.0);
    m.specular = 0.0;
    m.clearcoat = factor;
    m.clearcoat_alpha = coat_roughness * coat_roughness;
    m
}

/// The clear coat's furnace (KHR_materials_clearcoat's layering formula):
/// over a black base the coat alone reflects c Fc(wo) times its GGX lobe's
/// albedo; over a white Lambertian base the two never exceed 1, and sum to
/// (1 - c Fc) + c Fc E exactly.
#[test]
fn clearcoat_layers_integrate_to_the_albedo_the_extension_gives() {
    for (factor, coat_roughness, cos_o) in
        [(1.0f32, 0.3f32, 0.8), (0.6, 0.6, 0.4), (1.0, 0.8, 0.15)]
    {
        let a = (coat_roughness as f64).powi(2);
        let fc = |wo: DVec3| factor as f64 * (0.04 + 0.96 * (1.0 - wo.z).powi(5));
        let (gpu, cpu) = hemisphere_albedo(coated(0.0, factor, coat_roughness), cos_o, |wo, wi| {
            fc(wo) * ggx_specular(a, wo, wi)
        });
        assert!(
            (gpu - cpu).abs() < 2e-3 * cpu + 1e-5,
            "coat {factor} roughness {coat_roughness} over black, cos {cos_o}: GPU {gpu}, formula {cpu}"
        );
        let (gpu, cpu) = hemisphere_albedo(coated(1.0, factor, coat_roughness), cos_o, |wo, wi| {
            (1.0 - fc(wo)) * wi.z / PI + fc(wo) * ggx_specular(a, wo, wi)
        });
        assert!(gpu <= 1.0 + 2e-3, "coat over white: albedo {gpu} above 1");
        assert!(
            (gpu - cpu).abs() < 2e-3 * cpu,
            "coat {factor} roughness {coat_roughness} over white, cos {cos_o}: GPU {gpu}, formula {cpu}"
        );
    }
}

/// The coated BRDF's sampler (the coat's GGX lobe or the base's, mixed by
/// the coat's Fresnel weight) against its own pdf, the coat's normal tilted
/// away from the base's in one case; weights against f cos / pdf.
#[test]
fn clearcoat_sampling_matches_its_pdf_and_weights_match_eval() {
    let ctx = gpu();
    let scene = GpuScene::upload(&ctx, &layout::build(&light_scene()).unwrap()).unwrap();
    let probe = Probe::new(&ctx).unwrap();
    for (k, &(factor, coat_roughness, metallic, tilted, cos_o)) in [
        (1.0f32, 0.3f32, 0.0f32, false, 0.7f32),
        (0.5, 0.25, 1.0, false, 0.4),
        (1.0, 0.5, 0.0, true, 0.9),
    ]
    .iter()
    .enumerate()
    {
        let mut material = gltf_material(Vec3::new(0.8, 0.5, 0.3), metallic, 0.5, 0.0);
        material.clearcoat = factor;
        material.clearcoat_alpha = coat_roughness * coat_roughness;
        if tilted {
            material.coat_normal = Vec3::new(0.3, 0.1, 1.0).normalize().to_array();
        }
        let query = BsdfQuery {
            material,
            wo: Vec3::new((1.0 - cos_o * cos_o).sqrt(), 0.0, cos_o),
            ng: Vec3::Z,
            ns: Vec3::Z,
        };
        let name = format!(
            "clear coat {factor} roughness {coat_roughness} over metallic {metallic}, tilted {tilted}"
        );
        assert_sampling_fits(&ctx, &scene, &probe, &query, 70 + k as u32, &name);
    }
}
