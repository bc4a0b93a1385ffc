//! Exact readings of the shaft-tilt calibration sightings (docs/method/error-model.md §8, docs/method/model-eval.md `sim`).
//! These are the simulator's half of the estimators: the fits never see these formulas.

use nalgebra::Vector3;

use super::rot::{exp_neg_skew, rodrigues, wrap_deg};
use super::shaft::{ShaftKind, azimuth_axis, pitch_axis};

/// Truth for an azimuth shaft read by a fixed autocollimator on a mirror on the moving part
/// (radians).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct AzimuthMirrorTruth {
    /// Axis tilt `t`.
    pub tilt: [f64; 2],
    /// Mirror tilt `μ` in the moving frame (its normal is the azimuth axis of this tilt).
    pub mirror: [f64; 2],
    /// Instrument zero `z0`.
    pub zero: [f64; 2],
    /// Bearing wobble harmonics: `(k, [Ax, Bx, Ay, By])`, `k ≥ 2`.
    pub harmonics: Vec<(u32, [f64; 4])>,
}

impl AzimuthMirrorTruth {
    /// The reading `u(a) = (atan2(m_x, m_z), atan2(m_y, m_z)) + z0` with
    /// `m(a) = R(n, a)ᵀ m_rot`, wobble applied as the small rotation `q_az(w)`.
    pub fn reading(&self, a: f64) -> [f64; 2] {
        let n = azimuth_axis(self.tilt);
        let m_rot = azimuth_axis(self.mirror);
        let mut m = rodrigues(&n, a).transpose() * m_rot;
        if !self.harmonics.is_empty() {
            let (mut wx, mut wy) = (0.0, 0.0);
            for &(k, [ax, bx, ay, by]) in &self.harmonics {
                let (s, c) = (k as f64 * a).sin_cos();
                wx += ax * c + bx * s;
                wy += ay * c + by * s;
            }
            let q = ShaftKind::Azimuth.tilt_vector([wx, wy]);
            m = exp_neg_skew(&q).transpose() * m;
        }
        [m.x.atan2(m.z) + self.zero[0], m.y.atan2(m.z) + self.zero[1]]
    }
}

/// Truth for the pitch shaft read on the boresight normal by a level theodolite (radians, except
/// `a0_deg`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PitchAxisTruth {
    /// Collimation-type tilt κ.
    pub kappa: f64,
    /// Trunnion tilt i.
    pub i: f64,
    /// Azimuth of the theodolite's circle zero relative to the boresight at zero, degrees.
    pub a0_deg: f64,
    /// Tilt `(v_x, v_y)` of the gimbal base relative to the level theodolite frame.
    pub base_tilt: [f64; 2],
}

impl PitchAxisTruth {
    /// The azimuth reading (degrees) at pitch `theta` on face `face` (+1: γ = 0, pitch θ;
    /// −1: γ = 180°, pitch 180° − θ, the same pointing).
    pub fn reading_deg(&self, theta: f64, face: i8) -> f64 {
        let (gamma, pitch) = if face >= 0 {
            (0.0, theta)
        } else {
            (std::f64::consts::PI, std::f64::consts::PI - theta)
        };
        let c_t_g = exp_neg_skew(&Vector3::new(self.base_tilt[0], self.base_tilt[1], 0.0));
        let c_g_h = rodrigues(&Vector3::z(), gamma);
        let c_h_s = rodrigues(&pitch_axis(self.kappa, self.i), pitch);
        let c_t_s = c_h_s * c_g_h * c_t_g;
        let b = c_t_s.row(0);
        wrap_deg(b[1].atan2(b[0]).to_degrees() + self.a0_deg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::rot::as_to_rad;

    #[test]
    fn azimuth_reading_sweeps_a_cone_of_the_tilt() {
        // With a level mirror, u(a) − u(0) = (I − R2(a)) t: at half a turn the reading is 2t.
        let t = [as_to_rad(6.0), as_to_rad(-3.0)];
        let truth = AzimuthMirrorTruth {
            tilt: t,
            ..Default::default()
        };
        let u0 = truth.reading(0.0);
        let u180 = truth.reading(std::f64::consts::PI);
        assert!(u0[0].abs() < 1e-15 && u0[1].abs() < 1e-15);
        assert!((u180[0] - 2.0 * t[0]).abs() < 1e-10);
        assert!((u180[1] - 2.0 * t[1]).abs() < 1e-10);
    }

    #[test]
    fn pitch_readings_of_both_faces_agree_without_errors() {
        let truth = PitchAxisTruth {
            a0_deg: 12.5,
            ..Default::default()
        };
        for th in [-80.0f64, -10.0, 0.0, 45.0, 80.0] {
            let r1 = truth.reading_deg(th.to_radians(), 1);
            let r2 = truth.reading_deg(th.to_radians(), -1);
            assert!((r1 - 12.5).abs() < 1e-9 && (r2 - 12.5).abs() < 1e-9);
        }
    }
}
