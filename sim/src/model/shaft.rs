//! One tilted shaft (docs/method/error-model.md §1–§2): an exact rotation by the shaft angle about a unit axis
//! tilted by a small angle from its nominal direction, and its first-order form.

use nalgebra::{Matrix3, Vector3};

use super::rot::rodrigues;

/// Which kind of shaft: it fixes the nominal axis and the tilt parameterisation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ShaftKind {
    /// An azimuth shaft: nominal axis +z (down); tilt `t = (t1, t2)`.
    Azimuth,
    /// The pitch shaft: nominal axis +y (starboard); tilt `(kappa, i)`.
    Pitch,
}

impl ShaftKind {
    /// The nominal (untilted) axis `n0`.
    pub fn nominal_axis(self) -> Vector3<f64> {
        match self {
            ShaftKind::Azimuth => Vector3::z(),
            ShaftKind::Pitch => Vector3::y(),
        }
    }

    /// The exact tilted axis for a tilt (radians).
    pub fn axis(self, tilt: [f64; 2]) -> Vector3<f64> {
        match self {
            ShaftKind::Azimuth => azimuth_axis(tilt),
            ShaftKind::Pitch => pitch_axis(tilt[0], tilt[1]),
        }
    }

    /// The small tilt rotation vector `q` with `n ≈ n0 + q × n0` (§1).
    pub fn tilt_vector(self, tilt: [f64; 2]) -> Vector3<f64> {
        match self {
            ShaftKind::Azimuth => Vector3::new(-tilt[1], tilt[0], 0.0),
            ShaftKind::Pitch => Vector3::new(tilt[1], 0.0, -tilt[0]),
        }
    }
}

/// Azimuth axis of tilt `t`: `n = (sin e · t1/e, sin e · t2/e, cos e)`, `e = |t|`.
pub fn azimuth_axis(t: [f64; 2]) -> Vector3<f64> {
    let e = t[0].hypot(t[1]);
    if e == 0.0 {
        return Vector3::z();
    }
    // sin(e)/e → 1 smoothly; computing it directly is exact enough for every e > 0.
    let k = e.sin() / e;
    Vector3::new(k * t[0], k * t[1], e.cos())
}

/// Pitch axis of collimation-type tilt `kappa` and trunnion tilt `i`:
/// `n = (sin κ, cos κ cos i, cos κ sin i)`.
pub fn pitch_axis(kappa: f64, i: f64) -> Vector3<f64> {
    let (sk, ck) = kappa.sin_cos();
    let (si, ci) = i.sin_cos();
    Vector3::new(sk, ck * ci, ck * si)
}

/// `C_base^moving = R(n, a)` for a shaft of `kind` and `tilt` at angle `a` (all radians).
pub fn shaft_dcm(kind: ShaftKind, tilt: [f64; 2], a: f64) -> Matrix3<f64> {
    rodrigues(&kind.axis(tilt), a)
}

/// The exact error of a zero-calibrated shaft as a rotation vector in its base frame:
/// `C_true = C_0 exp(-[ε×])`, i.e. `ε = log(C_0ᵀ C_true)` (§2).
pub fn base_error_exact(kind: ShaftKind, tilt: [f64; 2], a: f64) -> Vector3<f64> {
    let c0 = rodrigues(&kind.nominal_axis(), a);
    let c = shaft_dcm(kind, tilt, a);
    super::rot::log_neg_skew(&(c0.transpose() * c))
}

/// The first-order base-frame error `ε = (I − R_act(n0, a)) q`, with `R_act = C_0ᵀ` (§2).
pub fn base_error_first_order(kind: ShaftKind, tilt: [f64; 2], a: f64) -> Vector3<f64> {
    let c0 = rodrigues(&kind.nominal_axis(), a);
    let q = kind.tilt_vector(tilt);
    q - c0.transpose() * q
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::rot::{as_to_rad, rad_to_as};
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn kinds() -> impl Strategy<Value = ShaftKind> {
        prop_oneof![Just(ShaftKind::Azimuth), Just(ShaftKind::Pitch)]
    }

    #[test]
    fn zero_angle_is_identity_whatever_the_tilt() {
        for kind in [ShaftKind::Azimuth, ShaftKind::Pitch] {
            let c = shaft_dcm(kind, [as_to_rad(30.0), as_to_rad(-12.0)], 0.0);
            assert_relative_eq!(c, Matrix3::identity(), epsilon = 1e-15);
        }
    }

    #[test]
    fn paper_one_parameter_pitch_matches_corrected_eq5_exact_form() {
        // docs/method/error-model.md §2.1: exact C_p^s for n = (0, cos ε, sin ε).
        let (th, eps) = (0.9_f64, as_to_rad(7.0));
        let (st, ct) = th.sin_cos();
        let (se, ce) = eps.sin_cos();
        let expected = Matrix3::new(
            ct,
            st * se,
            -st * ce,
            -st * se,
            ct + (1.0 - ct) * ce * ce,
            (1.0 - ct) * se * ce,
            st * ce,
            (1.0 - ct) * se * ce,
            ct + (1.0 - ct) * se * se,
        );
        assert_relative_eq!(
            shaft_dcm(ShaftKind::Pitch, [0.0, eps], th),
            expected,
            epsilon = 1e-15
        );
    }

    #[test]
    fn paper_one_parameter_azimuth_matches_corrected_eq9_exact_form() {
        // §2.2: n = (0, sin ε, cos ε), angle convention R_z(-γ) for the paper's counter-clockwise γ.
        let (g, eps) = (1.3_f64, as_to_rad(5.0));
        let (sg, cg) = g.sin_cos();
        let (se, ce) = eps.sin_cos();
        let expected = Matrix3::new(
            cg,
            -sg * ce,
            sg * se,
            sg * ce,
            cg + (1.0 - cg) * se * se,
            (1.0 - cg) * se * ce,
            -sg * se,
            (1.0 - cg) * se * ce,
            cg + (1.0 - cg) * ce * ce,
        );
        assert_relative_eq!(
            shaft_dcm(ShaftKind::Azimuth, [0.0, eps], -g),
            expected,
            epsilon = 1e-15
        );
    }

    #[test]
    fn worked_example_pitch_80_deg() {
        // model-eval-examples.json, case shaft_pitch_80_kappa.
        let tilt = [as_to_rad(4.0), as_to_rad(7.0)];
        let a = 80f64.to_radians();
        let ex = base_error_exact(ShaftKind::Pitch, tilt, a).map(rad_to_as);
        let fo = base_error_first_order(ShaftKind::Pitch, tilt, a).map(rad_to_as);
        assert_relative_eq!(
            ex,
            Vector3::new(
                9.723693766958391,
                -0.00015517068835030893,
                3.588246979718359
            ),
            epsilon = 1e-4
        );
        assert_relative_eq!(
            fo,
            Vector3::new(9.723693768380318, 0.0, 3.588246981753178),
            epsilon = 1e-4
        );
    }

    proptest! {
        #[test]
        fn tilted_shaft_is_orthonormal(kind in kinds(), t1 in -1e-3f64..1e-3, t2 in -1e-3f64..1e-3, a in -7.0f64..7.0) {
            let c = shaft_dcm(kind, [t1, t2], a);
            prop_assert!((c * c.transpose() - Matrix3::identity()).norm() < 1e-14);
            prop_assert!((c.determinant() - 1.0).abs() < 1e-14);
        }

        /// |ε| = 2 ε |sin(a/2)| and ε has no component along the shaft axis (first order, exact).
        #[test]
        fn first_order_error_magnitude_and_direction(kind in kinds(), t1 in -1e-4f64..1e-4, t2 in -1e-4f64..1e-4, a in -7.0f64..7.0) {
            let e = base_error_first_order(kind, [t1, t2], a);
            let eps = t1.hypot(t2);
            prop_assert!((e.norm() - 2.0 * eps * (a / 2.0).sin().abs()).abs() < 1e-18);
            prop_assert!(e.dot(&kind.nominal_axis()).abs() < 1e-18);
        }

        /// Exact and first-order errors agree to second order in the tilt: the difference is
        /// bounded by a small multiple of ε².
        #[test]
        fn exact_matches_first_order_to_second_order(kind in kinds(), t1 in -5e-4f64..5e-4, t2 in -5e-4f64..5e-4, a in -7.0f64..7.0) {
            let ex = base_error_exact(kind, [t1, t2], a);
            let fo = base_error_first_order(kind, [t1, t2], a);
            let eps = t1.hypot(t2);
            prop_assert!((ex - fo).norm() <= 4.0 * eps * eps + 1e-15,
                "diff {} for eps {}", (ex - fo).norm(), eps);
            // And the exact error is also nearly perpendicular to the shaft axis.
            prop_assert!(ex.dot(&kind.nominal_axis()).abs() <= 4.0 * eps * eps + 1e-15);
        }
    }
}
