#define_import_path caustic::math

const PI: f32 = 3.14159265358979323846;
const TWO_PI: f32 = 6.28318530717958647692;
const INV_PI: f32 = 0.31830988618379067154;
const INV_FOUR_PI: f32 = 0.07957747154594766788;
const F32_MAX: f32 = 3.40282347e+38;

fn luminance(c: vec3f) -> f32 {
    return dot(c, vec3f(0.2126, 0.7152, 0.0722));
}

fn max_component(v: vec3f) -> f32 {
    return max(v.x, max(v.y, v.z));
}

// True for +-Inf and NaN: tests the exponent bits, which no optimiser folds away
// (unlike `x != x`).
fn is_non_finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) == 0x7f800000u;
}

fn any_non_finite(v: vec3f) -> bool {
    return is_non_finite(v.x) || is_non_finite(v.y) || is_non_finite(v.z);
}

// Orthonormal basis around a unit vector n (Duff et al. 2017, "Building an
// Orthonormal Basis, Revisited"): branchless and continuous except at n.z = -1.
struct Frame {
    t: vec3f,
    b: vec3f,
    n: vec3f,
}

fn frame_from_normal(n: vec3f) -> Frame {
    let s = select(-1.0, 1.0, n.z >= 0.0);
    let a = -1.0 / (s + n.z);
    let b = n.x * n.y * a;
    let t = vec3f(1.0 + s * n.x * n.x * a, s * b, -s * n.x);
    let bt = vec3f(b, s + n.y * n.y * a, -n.y);
    return Frame(t, bt, n);
}

fn frame_to_world(f: Frame, v: vec3f) -> vec3f {
    return f.t * v.x + f.b * v.y + f.n * v.z;
}

fn frame_to_local(f: Frame, v: vec3f) -> vec3f {
    return vec3f(dot(v, f.t), dot(v, f.b), dot(v, f.n));
}

// Veach's power heuristic with beta = 2, written so that an infinite pdf (a delta
// lobe) gives weight 1 without producing NaN.
fn power_heuristic(pdf_a: f32, pdf_b: f32) -> f32 {
    if (pdf_a >= F32_MAX) {
        return 1.0;
    }
    let a = pdf_a * pdf_a;
    let b = pdf_b * pdf_b;
    if (a + b <= 0.0) {
        return 0.0;
    }
    return a / (a + b);
}
