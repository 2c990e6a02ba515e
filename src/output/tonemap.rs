//! View transforms: exposed linear radiance to display-referred linear RGB
//! in [0, 1] (the sRGB transfer curve comes after).
//!
//! - `neutral`: Khronos PBR Neutral, the default. Base colours up to 0.76
//!   come out as they went in (less the 0.04 that a dielectric's Fresnel adds
//!   under white light), hue kept; only highlights are compressed, toward white.
//! - `aces`: Narkowicz's 2015 fit of the ACES filmic curve per channel on
//!   `0.6 x`: a filmic look, which darkens and shifts flat colours.
//! - `agx`: Sobotka's AgX with the common sixth-order fit of its base
//!   contrast curve: filmic, desaturating bright colours as film does.
//! - `clamp`: each channel clipped to [0, 1] (exact for values that fit, the
//!   choice for comparisons and furnace images).

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Tonemap {
    #[default]
    Neutral,
    Aces,
    Agx,
    Clamp,
}

impl Tonemap {
    /// The display value in [0, 1] of a non-negative exposed radiance.
    pub fn apply(self, rgb: [f32; 3]) -> [f32; 3] {
        let rgb = rgb.map(|v| v.max(0.0));
        match self {
            Tonemap::Neutral => neutral(rgb),
            Tonemap::Aces => rgb.map(aces),
            Tonemap::Agx => agx(rgb),
            Tonemap::Clamp => rgb.map(|v| v.min(1.0)),
        }
    }
}

/// Khronos PBR Neutral (the reference formulation of its specification).
fn neutral([r, g, b]: [f32; 3]) -> [f32; 3] {
    const START_COMPRESSION: f32 = 0.8 - 0.04;
    const DESATURATION: f32 = 0.15;
    let x = r.min(g).min(b);
    let offset = if x < 0.08 { x - 6.25 * x * x } else { 0.04 };
    let color = [r - offset, g - offset, b - offset];
    let peak = color[0].max(color[1]).max(color[2]);
    if peak < START_COMPRESSION {
        return color;
    }
    let d = 1.0 - START_COMPRESSION;
    let new_peak = 1.0 - d * d / (peak + d - START_COMPRESSION);
    let g = 1.0 - 1.0 / (DESATURATION * (peak - new_peak) + 1.0);
    color.map(|c| {
        let c = c * new_peak / peak;
        (c + (new_peak - c) * g).clamp(0.0, 1.0)
    })
}

fn aces(x: f32) -> f32 {
    let x = 0.6 * x;
    (x * (2.51 * x + 0.03) / (x * (2.43 * x + 0.59) + 0.14)).clamp(0.0, 1.0)
}

/// AgX's inset matrix (rows applied to linear Rec.709), its outset inverse,
/// and the log2 exposure range its curve spans.
const AGX_INSET: [[f32; 3]; 3] = [
    [0.842_479_06, 0.078_433_6, 0.079_223_745],
    [0.042_328_242, 0.878_468_6, 0.079_166_13],
    [0.042_375_655, 0.078_433_6, 0.879_143],
];
const AGX_OUTSET: [[f32; 3]; 3] = [
    [1.196_879, -0.098_020_88, -0.099_029_74],
    [-0.052_896_85, 1.151_903_1, -0.098_961_18],
    [-0.052_971_635, -0.098_043_45, 1.151_073_7],
];
const AGX_MIN_EV: f32 = -12.473_93;
const AGX_MAX_EV: f32 = 4.026_069;

fn mul(m: &[[f32; 3]; 3], v: [f32; 3]) -> [f32; 3] {
    m.map(|row| row[0] * v[0] + row[1] * v[1] + row[2] * v[2])
}

fn agx(rgb: [f32; 3]) -> [f32; 3] {
    let curve = |v: f32| {
        let ev = v.max(1e-10).log2().clamp(AGX_MIN_EV, AGX_MAX_EV);
        let x = (ev - AGX_MIN_EV) / (AGX_MAX_EV - AGX_MIN_EV);
        let (x2, x4) = (x * x, x * x * x * x);
        15.5 * x4 * x2 - 40.14 * x4 * x + 31.96 * x4 - 6.868 * x2 * x + 0.4298 * x2 + 0.1191 * x
            - 0.00232
    };
    // The curve's output is display-encoded (a 2.2 gamma): back to linear.
    mul(&AGX_OUTSET, mul(&AGX_INSET, rgb).map(curve)).map(|v| v.max(0.0).powf(2.2).min(1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALL: [Tonemap; 4] = [
        Tonemap::Neutral,
        Tonemap::Aces,
        Tonemap::Agx,
        Tonemap::Clamp,
    ];

    #[test]
    fn every_view_transform_is_monotone_bounded_and_keeps_greys_grey() {
        for t in ALL {
            let mut previous = -1.0;
            for i in 0..2000 {
                let v = i as f32 * 0.01;
                let [r, g, b] = t.apply([v; 3]);
                // Within a quarter of a display step (AgX's published matrices round).
                assert!(
                    (r - g).abs() < 1e-3 && (g - b).abs() < 1e-3,
                    "{t:?} {v}: {r} {g} {b}"
                );
                // AgX's polynomial fit wiggles by 4e-6 at its top.
                assert!(
                    (0.0..=1.0).contains(&r) && r >= previous - 1e-5,
                    "{t:?} {v}: {r} after {previous}"
                );
                previous = r;
            }
            assert!(previous > 0.85, "{t:?} never reaches white: {previous}");
            assert_eq!(
                t.apply([0.0; 3]).map(|v| (v * 1e3).round()),
                [0.0; 3],
                "{t:?}"
            );
        }
    }

    #[test]
    fn neutral_keeps_base_colours_and_their_hue() {
        // Below the compression start: the colour less the Fresnel offset.
        let [r, g, b] = neutral([0.6, 0.3, 0.1]);
        assert!((r - 0.56).abs() < 1e-6 && (g - 0.26).abs() < 1e-6 && (b - 0.06).abs() < 1e-6);
        // A bright saturated orange (glTF's UnlitTest #FF7F00) stays orange:
        // red on top, green at about a fifth of it, blue near zero.
        let [r, g, b] = neutral([1.0, 0.212, 0.0]);
        assert!(
            r > 0.85 && (g / r - 0.22).abs() < 0.02 && b < 0.02,
            "{r} {g} {b}"
        );
        // ACES loses a fifth of the same red.
        assert!(aces(1.0) < 0.81);
        // White 1 is compressed to 1 - 0.24^2 / 0.44 as the formula says.
        let [w, _, _] = neutral([1.0; 3]);
        assert!((w - (1.0 - 0.0576 / 0.44)).abs() < 1e-5, "{w}");
    }

    #[test]
    fn agx_matrices_are_inverse_enough_and_desaturate_highlights() {
        for c in 0..3 {
            let mut unit = [0.0; 3];
            unit[c] = 1.0;
            let back = mul(&AGX_OUTSET, mul(&AGX_INSET, unit));
            for (k, v) in back.iter().enumerate() {
                let expected = if k == c { 1.0 } else { 0.0 };
                assert!((v - expected).abs() < 1e-3, "{c}: {back:?}");
            }
        }
        // A very bright pure red goes toward white.
        let [r, g, b] = agx([40.0, 0.0, 0.0]);
        assert!(r > 0.9 && g > 0.2 && b > 0.2, "{r} {g} {b}");
    }
}
