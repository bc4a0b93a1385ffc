//! Rotation primitives in the conventions of docs/method/error-model.md §1: passive DCMs
//! (`v^b = C_a^b v^a`), FRD body frames, NED navigation frame.
//!
//! Everything here is plain `f64` radians; the `*_as`/`*_deg` helpers convert at the edges.

use nalgebra::{Matrix3, Vector3};

/// Arcseconds per radian.
pub const AS_PER_RAD: f64 = 180.0 * 3600.0 / std::f64::consts::PI;

/// Arcseconds to radians.
#[inline]
pub fn as_to_rad(x: f64) -> f64 {
    x / AS_PER_RAD
}

/// Radians to arcseconds.
#[inline]
pub fn rad_to_as(x: f64) -> f64 {
    x * AS_PER_RAD
}

/// Wrap an angle in radians to (-pi, pi].
#[inline]
pub fn wrap_pi(a: f64) -> f64 {
    let two_pi = 2.0 * std::f64::consts::PI;
    let mut r = a.rem_euclid(two_pi);
    if r > std::f64::consts::PI {
        r -= two_pi;
    }
    r
}

/// Wrap an angle in radians to [0, 2π) (`rem_euclid` alone gives 2π for tiny negative angles).
#[inline]
pub fn wrap_2pi(a: f64) -> f64 {
    let two_pi = 2.0 * std::f64::consts::PI;
    let r = a.rem_euclid(two_pi);
    if r >= two_pi { 0.0 } else { r }
}

/// Wrap an angle in degrees to (-180, 180].
#[inline]
pub fn wrap_deg(a: f64) -> f64 {
    let mut r = a.rem_euclid(360.0);
    if r > 180.0 {
        r -= 360.0;
    }
    r
}

/// The cross-product matrix `[v×]`, so that `[v×] w = v × w`.
#[inline]
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Passive elementary rotation about x (eq. 16's `R_x`).
#[inline]
pub fn rx(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, s, 0.0, -s, c)
}

/// Passive elementary rotation about y.
#[inline]
pub fn ry(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, 0.0, -s, 0.0, 1.0, 0.0, s, 0.0, c)
}

/// Passive elementary rotation about z.
#[inline]
pub fn rz(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0)
}

/// Passive rotation by `a` about the unit axis `n` (Rodrigues):
/// `R(n, a) = cos a I - sin a [n×] + (1 - cos a) n nᵀ`.
#[inline]
pub fn rodrigues(n: &Vector3<f64>, a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    rodrigues_sc(n, s, c)
}

/// [`rodrigues`] from a precomputed sine and cosine of the angle (hot loops reuse them).
#[inline]
pub fn rodrigues_sc(n: &Vector3<f64>, s: f64, c: f64) -> Matrix3<f64> {
    let k = 1.0 - c;
    let (x, y, z) = (n.x, n.y, n.z);
    Matrix3::new(
        c + k * x * x,
        k * x * y + s * z,
        k * x * z - s * y,
        k * x * y - s * z,
        c + k * y * y,
        k * y * z + s * x,
        k * x * z + s * y,
        k * y * z - s * x,
        c + k * z * z,
    )
}

/// `exp(-[v×])`: the passive DCM of a rotation vector `v` (radians). Exact for any size.
#[inline]
pub fn exp_neg_skew(v: &Vector3<f64>) -> Matrix3<f64> {
    let a = v.norm();
    if a < 1e-300 {
        return Matrix3::identity();
    }
    rodrigues(&(v / a), a)
}

/// The inverse of [`exp_neg_skew`]: the rotation vector `e` with `C = exp(-[e×])`.
///
/// Accurate for small angles (it uses atan2 of the skew part and the trace rather than acos),
/// which matters here because every error of interest is a few arcseconds.
#[inline]
pub fn log_neg_skew(c: &Matrix3<f64>) -> Vector3<f64> {
    let v = Vector3::new(
        c[(1, 2)] - c[(2, 1)],
        c[(2, 0)] - c[(0, 2)],
        c[(0, 1)] - c[(1, 0)],
    ) * 0.5;
    let s = v.norm();
    let cos = 0.5 * (c.trace() - 1.0);
    if s < 1e-12 {
        // sin(angle) ≈ angle: the skew part is the rotation vector itself (to 1e-24).
        if cos > 0.0 {
            return v;
        }
        // Half a turn: recover the axis from the symmetric part.
        let b = (c + Matrix3::identity()) * 0.5;
        let col = (0..3)
            .max_by(|&i, &j| b[(i, i)].total_cmp(&b[(j, j)]))
            .unwrap_or(0);
        let axis = b.column(col).normalize();
        return axis * std::f64::consts::PI;
    }
    let angle = s.atan2(cos);
    v * (angle / s)
}

/// 3-2-1 Euler angles `(heading, pitch, roll)` of a passive DCM `C_n^X = R_x(roll) R_y(pitch) R_z(heading)`.
#[inline]
pub fn euler_hpr(c: &Matrix3<f64>) -> (f64, f64, f64) {
    let heading = c[(0, 1)].atan2(c[(0, 0)]);
    let pitch = (-c[(0, 2)]).clamp(-1.0, 1.0).asin();
    let roll = c[(1, 2)].atan2(c[(2, 2)]);
    (heading, pitch, roll)
}

/// The DCM of Euler angles: `R_x(roll) R_y(pitch) R_z(heading)`.
#[inline]
pub fn dcm_from_rph(roll: f64, pitch: f64, heading: f64) -> Matrix3<f64> {
    rx(roll) * ry(pitch) * rz(heading)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn unit(v: [f64; 3]) -> Option<Vector3<f64>> {
        let v = Vector3::from(v);
        (v.norm() > 1e-3).then(|| v.normalize())
    }

    #[test]
    fn elementary_rotations_are_rodrigues_about_the_axes() {
        for a in [-2.0, -0.3, 0.0, 0.7, 3.0] {
            assert_relative_eq!(rodrigues(&Vector3::x(), a), rx(a), epsilon = 1e-15);
            assert_relative_eq!(rodrigues(&Vector3::y(), a), ry(a), epsilon = 1e-15);
            assert_relative_eq!(rodrigues(&Vector3::z(), a), rz(a), epsilon = 1e-15);
        }
    }

    #[test]
    fn positive_azimuth_is_clockwise_seen_from_above() {
        // A frame turned clockwise (seen from above, z down) by 90° sees north on its port side.
        let north = Vector3::new(1.0, 0.0, 0.0);
        let v = rz(std::f64::consts::FRAC_PI_2) * north;
        assert_relative_eq!(v, Vector3::new(0.0, -1.0, 0.0), epsilon = 1e-15);
    }

    #[test]
    fn log_handles_half_turn() {
        let c = rx(std::f64::consts::PI);
        let e = log_neg_skew(&c);
        assert_relative_eq!(e.norm(), std::f64::consts::PI, epsilon = 1e-9);
        assert_relative_eq!(exp_neg_skew(&e), c, epsilon = 1e-9);
    }

    proptest! {
        #[test]
        fn rodrigues_is_orthonormal(n in prop::array::uniform3(-1.0f64..1.0), a in -10.0f64..10.0) {
            if let Some(n) = unit(n) {
                let r = rodrigues(&n, a);
                prop_assert!((r * r.transpose() - Matrix3::identity()).norm() < 1e-14);
                prop_assert!((r.determinant() - 1.0).abs() < 1e-14);
                // The axis is fixed by the rotation.
                prop_assert!((r * n - n).norm() < 1e-14);
            }
        }

        #[test]
        fn log_inverts_exp(v in prop::array::uniform3(-1.5f64..1.5)) {
            let v = Vector3::from(v);
            let back = log_neg_skew(&exp_neg_skew(&v));
            prop_assert!((back - v).norm() < 1e-12);
        }

        #[test]
        fn log_inverts_exp_for_arcsecond_vectors(v in prop::array::uniform3(-100.0f64..100.0)) {
            let v = Vector3::from(v).map(as_to_rad);
            let back = log_neg_skew(&exp_neg_skew(&v));
            prop_assert!(rad_to_as((back - v).norm()) < 1e-9);
        }

        #[test]
        fn euler_round_trip(h in -3.1f64..3.1, p in -1.5f64..1.5, r in -3.1f64..3.1) {
            let (h2, p2, r2) = euler_hpr(&dcm_from_rph(r, p, h));
            prop_assert!(wrap_pi(h2 - h).abs() < 1e-9);
            prop_assert!((p2 - p).abs() < 1e-9);
            prop_assert!(wrap_pi(r2 - r).abs() < 1e-9);
        }

        #[test]
        fn wrap_deg_range(a in -1e4f64..1e4) {
            let w = wrap_deg(a);
            prop_assert!(w > -180.0 && w <= 180.0);
            prop_assert!(((w - a) / 360.0 - ((w - a) / 360.0).round()).abs() < 1e-9);
        }

        #[test]
        fn wrap_2pi_range(a in -1e3f64..1e3, tiny in -1e-15f64..0.0) {
            let tau = std::f64::consts::TAU;
            for x in [a, tiny, a.floor() * tau + tiny] {
                let w = wrap_2pi(x);
                prop_assert!((0.0..tau).contains(&w), "{x} -> {w}");
                prop_assert!(wrap_pi(w - x).abs() < 1e-9);
            }
        }
    }
}
