//! The optics of a simulated theodolite on the bench: what the instrument reads for a line of
//! sight, and which line of sight each sighting of docs/method/bench-layout.md §2.3 produces.
//!
//! * [`InstrumentErrors`] and [`observe`]: the exact observation chain of docs/method/bench-layout.md §2.2
//!   (circle zero, residual standing-axis tilt, alidade, tilted trunnion, collimation, vertical
//!   index), with the sign change between the faces of §2.1. [`observe_first_order`] is the
//!   first-order form of §2.1, kept as the reference the exact chain is tested against.
//! * [`BenchTruth`], [`Mirror`], [`Pentaprism`] and [`Sighting`]: the direction (unit vector in
//!   the level frame L, from the instrument outward) that a station sights, as a function of the
//!   live shaft angles. This is deliberately separate from the GeoCOM server: the server only
//!   needs a [`Sighting`], so the full bench can plug in its own closure later.
//!
//! Conventions: L has x fore-aft (bow), y starboard, z down; DCMs are passive
//! (docs/method/error-model.md §1); angles are radians. Hz reads clockwise in [0, 2π), V is the zenith angle,
//! face I for V < π.

use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::fmt;
use std::sync::Arc;

use nalgebra::{Matrix3, Vector3};

use crate::bench::ShaftAngles;
use crate::model::rot::{exp_neg_skew, rodrigues, rx, ry, rz, wrap_2pi};

/// Telescope face. Face I has V < 180°.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Face {
    /// Face I (GeoCOM `TMC_FACE_1`, wire value 0).
    I,
    /// Face II (GeoCOM `TMC_FACE_2`, wire value 1).
    II,
}

impl Face {
    /// The other face.
    pub fn other(self) -> Face {
        match self {
            Face::I => Face::II,
            Face::II => Face::I,
        }
    }

    /// The face a zenith reading `v` (radians) belongs to.
    pub fn of_zenith(v: f64) -> Face {
        if v.rem_euclid(TAU) < PI {
            Face::I
        } else {
            Face::II
        }
    }
}

/// The instrument's own errors (docs/method/bench-layout.md §2.1), radians unless stated.
///
/// `residual_tilt` is the standing-axis tilt **w** left after compensation (it applies while the
/// compensator is on); `setup_tilt` is the tilt of the set-up itself, which the compensator reads
/// out (GeoCOM CrossIncline/LengthIncline) and which applies in full while it is off.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct InstrumentErrors {
    /// Circle-zero azimuth ω of the station in L.
    pub circle_zero: f64,
    /// Collimation error c: in face I the line of sight lies to the left of the normal to the
    /// tilting axis.
    pub collimation: f64,
    /// Tilting-axis error a: in face I the right-hand end of the tilting axis is high.
    pub tilt_axis: f64,
    /// Vertical index error i: `V_I + V_II = 360° + 2i`.
    pub vertical_index: f64,
    /// Residual standing-axis tilt **w** = (w_x, w_y) in L with the compensator on.
    pub residual_tilt: [f64; 2],
    /// Set-up tilt (x, y) in L: reported by the compensator, and the whole of **w** when it is off.
    pub setup_tilt: [f64; 2],
    /// σ of one face reading (0.5″ default); Hz gets σ/sin V.
    pub sigma: f64,
    /// σ of the compensator readings (CrossIncline/LengthIncline).
    pub sigma_incline: f64,
    /// Linear drift of Hz, rad/s of simulated time.
    pub drift_hz: f64,
    /// Linear drift of V, rad/s of simulated time.
    pub drift_v: f64,
}

/// One arcsecond in radians.
const ARCSEC: f64 = PI / (180.0 * 3600.0);

impl Default for InstrumentErrors {
    fn default() -> Self {
        Self {
            circle_zero: 0.0,
            collimation: 0.0,
            tilt_axis: 0.0,
            vertical_index: 0.0,
            residual_tilt: [0.0; 2],
            setup_tilt: [0.0; 2],
            sigma: 0.5 * ARCSEC,
            sigma_incline: 0.2 * ARCSEC,
            drift_hz: 0.0,
            drift_v: 0.0,
        }
    }
}

/// The error-free (Hz, V) of a line of sight `d` (unit, in L) for a station with circle zero ω.
pub fn ideal_angles(d: &Vector3<f64>, circle_zero: f64) -> (f64, f64) {
    let a = d.y.atan2(d.x);
    let z = (-d.z).clamp(-1.0, 1.0).acos();
    (wrap_2pi(a - circle_zero), z)
}

/// The exact reading (Hz, V) of the line of sight `d` (unit vector in L, from the instrument
/// outward) in `face`, with standing-axis tilt `w` (in L), by the chain of docs/method/bench-layout.md §2.2.
///
/// Returns `None` where the chain has no solution (a sight within about `|a| + |c|` of the
/// zenith or nadir).
pub fn observe(
    d: &Vector3<f64>,
    face: Face,
    errors: &InstrumentErrors,
    w: [f64; 2],
) -> Option<(f64, f64)> {
    let (a, c) = (errors.tilt_axis, errors.collimation);
    let c_lt = rz(errors.circle_zero);
    let w_t = c_lt * Vector3::new(w[0], w[1], 0.0);
    let c_ta0 = exp_neg_skew(&Vector3::new(w_t.y, -w_t.x, 0.0));
    let d0 = c_ta0 * c_lt * d.normalize();
    let rho = d0.x.hypot(d0.y);
    if rho < 1e-12 {
        return None;
    }
    let alpha = d0.y.atan2(d0.x);
    let s = (a.sin() * d0.z - a.cos() * c.sin()) / (rho * a.cos());
    if !(-1.0..=1.0).contains(&s) {
        return None;
    }
    let hz = match face {
        Face::I => alpha - s.asin(),
        Face::II => alpha - PI + s.asin(),
    };
    let n_t = Vector3::new(0.0, a.cos(), -a.sin());
    let d_a = rz(hz) * d0;
    let d_k = Vector3::new(c.cos(), -c.sin(), 0.0);
    let p = d_a - n_t * n_t.dot(&d_a);
    let q = d_k - n_t * n_t.dot(&d_k);
    let e = (-(n_t.cross(&p)).dot(&q)).atan2(p.dot(&q));
    let v = FRAC_PI_2 - e + errors.vertical_index;
    Some((wrap_2pi(hz), wrap_2pi(v)))
}

/// The first-order observation equations of docs/method/bench-layout.md §2.1 (the reference for tests and
/// for reductions): they agree with [`observe`] to < 0.005″ for errors ≤ 20″ and |90° − Z| ≤ 35°.
pub fn observe_first_order(
    d: &Vector3<f64>,
    face: Face,
    errors: &InstrumentErrors,
    w: [f64; 2],
) -> (f64, f64) {
    let a_az = d.y.atan2(d.x);
    let z = (-d.z).clamp(-1.0, 1.0).acos();
    let tau_l = w[0] * a_az.cos() + w[1] * a_az.sin();
    let tau_t = w[0] * a_az.sin() - w[1] * a_az.cos();
    let (c, a, i) = (errors.collimation, errors.tilt_axis, errors.vertical_index);
    let cot = z.cos() / z.sin();
    let base = a_az - errors.circle_zero;
    match face {
        Face::I => (
            wrap_2pi(base + c / z.sin() + a * cot + tau_t * cot),
            wrap_2pi(z + i - tau_l),
        ),
        Face::II => (
            wrap_2pi(base + PI - c / z.sin() - a * cot + tau_t * cot),
            wrap_2pi(TAU - z + i + tau_l),
        ),
    }
}

/// The compensator's (cross, length) inclination for an alidade pointing at circle reading `hz`:
/// the set-up tilt resolved along the line of sight (length, positive when the upper end of the
/// standing axis leans towards the target) and across it (cross, positive leaning left).
/// **[inference]**: the GeoCOM manuals do not state the sign convention of these outputs.
pub fn compensator_reading(setup_tilt: [f64; 2], circle_zero: f64, hz: f64) -> (f64, f64) {
    let az = hz + circle_zero;
    let length = setup_tilt[0] * az.cos() + setup_tilt[1] * az.sin();
    let cross = setup_tilt[0] * az.sin() - setup_tilt[1] * az.cos();
    (cross, length)
}

pub use crate::model::shaft::{azimuth_axis, pitch_axis};

/// The true geometry of the bench that the theodolites see (docs/method/bench-layout.md §1), radians.
///
/// All defaults are zero: a perfect bench.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct BenchTruth {
    /// INS-to-ship residual ξ_I = (φ_I, θ_I, ψ_I): `C_L^I = R_x(φ) R_y(θ) R_z(ψ)`.
    pub xi_ins: [f64; 3],
    /// Azimuth misalignment of cube C2 about z_I (bench-layout §1.2: within 1′ of P +x).
    pub c2_azimuth: f64,
    /// INS azimuth-shaft tilt **t**_β.
    pub t_beta: [f64; 2],
    /// Tilt of P's top face relative to z_b (0 when P defines b).
    pub mu_p: [f64; 2],
    /// Gimbal-base offsets (ρ_x, ρ_y, ΔH_z): `C_I^g = R_x(ρ_x) R_y(ρ_y) R_z(ΔH_z)`.
    pub calib: [f64; 3],
    /// Star azimuth-shaft tilt **t**_γ.
    pub t_gamma: [f64; 2],
    /// Pitch-axis parameters (κ, i).
    pub pitch: [f64; 2],
    /// Squareness σ_xy of cube C1 (its +y normal is `sin σ x_s + cos σ y_s`).
    pub sigma_xy: f64,
    /// Fixture constant **μ**_M of mirror M (`ν_M ≈ z_s + (μ1, μ2, 0)`).
    pub mu_m: [f64; 2],
}

/// A mirror face of the bench (docs/method/bench-layout.md §1.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mirror {
    /// P +x, the INS azimuth mirror: `x_b`.
    PPlusX,
    /// P top face: `−ν_P`.
    PTop,
    /// C2 +x: `x_I` (turned by the C2 azimuth misalignment).
    C2PlusX,
    /// C2 +y: `y_I`.
    C2PlusY,
    /// C1 +x: `x_s`.
    C1PlusX,
    /// C1 +y: `sin σ x_s + cos σ y_s`.
    C1PlusY,
    /// M top face: `−ν_M`.
    MTop,
    /// The liquid horizon: `−z_L` exactly.
    LiquidHorizon,
}

fn unit_rows(c: &Matrix3<f64>, v_body: Vector3<f64>) -> Vector3<f64> {
    // A body-frame vector in L: v^L = (C_L^X)^T v^X.
    (c.transpose() * v_body).normalize()
}

impl BenchTruth {
    /// `C_L^I`.
    pub fn c_l_i(&self) -> Matrix3<f64> {
        rx(self.xi_ins[0]) * ry(self.xi_ins[1]) * rz(self.xi_ins[2])
    }

    /// `C_L^b = R(n_β, β) C_L^I`.
    pub fn c_l_b(&self, beta: f64) -> Matrix3<f64> {
        rodrigues(&azimuth_axis(self.t_beta), beta) * self.c_l_i()
    }

    /// `C_L^s = R(n_θ, θ) R(n_γ, γ) C_I^g C_L^I`.
    pub fn c_l_s(&self, gamma: f64, theta: f64) -> Matrix3<f64> {
        let c_i_g = rx(self.calib[0]) * ry(self.calib[1]) * rz(self.calib[2]);
        rodrigues(&pitch_axis(self.pitch[0], self.pitch[1]), theta)
            * rodrigues(&azimuth_axis(self.t_gamma), gamma)
            * c_i_g
            * self.c_l_i()
    }

    /// The outward normal of `mirror` in L at the shaft angles `q`.
    pub fn normal(&self, mirror: Mirror, q: &ShaftAngles) -> Vector3<f64> {
        match mirror {
            Mirror::PPlusX => unit_rows(&self.c_l_b(q.beta), Vector3::x()),
            Mirror::PTop => -unit_rows(
                &self.c_l_b(q.beta),
                Vector3::new(self.mu_p[0], self.mu_p[1], 1.0),
            ),
            Mirror::C2PlusX => unit_rows(&(rz(self.c2_azimuth) * self.c_l_i()), Vector3::x()),
            Mirror::C2PlusY => unit_rows(&(rz(self.c2_azimuth) * self.c_l_i()), Vector3::y()),
            Mirror::C1PlusX => unit_rows(&self.c_l_s(q.gamma, q.theta), Vector3::x()),
            Mirror::C1PlusY => unit_rows(
                &self.c_l_s(q.gamma, q.theta),
                Vector3::new(self.sigma_xy.sin(), self.sigma_xy.cos(), 0.0),
            ),
            Mirror::MTop => -unit_rows(
                &self.c_l_s(q.gamma, q.theta),
                Vector3::new(self.mu_m[0], self.mu_m[1], 1.0),
            ),
            Mirror::LiquidHorizon => -Vector3::z(),
        }
    }
}

/// A pentaprism that turns a horizontal beam at azimuth `azimuth` down onto a face-up mirror
/// (docs/method/bench-layout.md §2.3): `R_p = Q R_act(d0 × z, 90° + δ_p) Qᵀ`, `Q = exp([q_p×])` (active).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Pentaprism {
    /// Input azimuth A_p in L.
    pub azimuth: f64,
    /// Deviation error δ_p.
    pub deviation: f64,
    /// Misorientation **q**_p (rotation vector, active).
    pub misorientation: [f64; 3],
}

impl Pentaprism {
    /// The active rotation `R_p` that maps the instrument's line of sight onto the beam below the
    /// prism.
    pub fn rotation(&self) -> Matrix3<f64> {
        let d0 = Vector3::new(self.azimuth.cos(), self.azimuth.sin(), 0.0);
        let axis = d0.cross(&Vector3::z()).normalize();
        // Active rotations are the transposes of the passive ones of `rot`.
        let q = exp_neg_skew(&Vector3::from(self.misorientation)).transpose();
        let r = rodrigues(&axis, FRAC_PI_2 + self.deviation).transpose();
        q * r * q.transpose()
    }

    /// The line of sight `d = R_pᵀ ν` that autocollimates on a face-up mirror whose downward
    /// normal line is `nu`.
    pub fn line_of_sight(&self, nu: &Vector3<f64>) -> Vector3<f64> {
        (self.rotation().transpose() * nu).normalize()
    }
}

type SightingFn = dyn Fn(&ShaftAngles) -> Option<Vector3<f64>> + Send + Sync;

/// What a station sights: a line of sight (unit vector in L, from the instrument outward) as a
/// function of the live shaft angles, or `None` when nothing is in view.
///
/// Cheap to clone. Build one from the constructors below or from any closure with
/// [`Sighting::new`], which is how the full bench plugs in.
#[derive(Clone)]
pub struct Sighting(Arc<SightingFn>);

impl fmt::Debug for Sighting {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Sighting(..)")
    }
}

impl Sighting {
    /// A sighting from any function of the shaft angles.
    pub fn new(f: impl Fn(&ShaftAngles) -> Option<Vector3<f64>> + Send + Sync + 'static) -> Self {
        Self(Arc::new(f))
    }

    /// A fixed line of sight.
    pub fn fixed(d: Vector3<f64>) -> Self {
        let d = d.normalize();
        Self::new(move |_| Some(d))
    }

    /// Autocollimation on a face with outward normal **m**: `d = −m`.
    pub fn autocollimation(truth: BenchTruth, mirror: Mirror) -> Self {
        Self::new(move |q| Some(-truth.normal(mirror, q)))
    }

    /// A target point (F, or the other station of a mutual sighting): `d = (p_to − p_from)/|·|`.
    pub fn point(from: Vector3<f64>, to: Vector3<f64>) -> Self {
        Self::fixed(to - from)
    }

    /// Through a pentaprism onto a face-up mirror (P top, M top or the liquid horizon):
    /// `d = R_pᵀ ν` with ν the mirror's downward normal line (`ν = −m`).
    pub fn through_pentaprism(prism: Pentaprism, truth: BenchTruth, mirror: Mirror) -> Self {
        let r_t = prism.rotation().transpose();
        Self::new(move |q| Some((r_t * -truth.normal(mirror, q)).normalize()))
    }

    /// The line of sight at the shaft angles `q`.
    pub fn direction(&self, q: &ShaftAngles) -> Option<Vector3<f64>> {
        (self.0)(q).filter(|d| d.iter().all(|x| x.is_finite()) && d.norm() > 0.0)
    }
}

/// A serializable description of a [`Sighting`] for configuration files (docs/method/bench-layout.md §2.3).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum SightingSpec {
    /// Autocollimation on a mirror face.
    Autocollimation {
        /// The face.
        mirror: Mirror,
    },
    /// Through a pentaprism onto a face-up mirror.
    Pentaprism {
        /// The prism.
        #[serde(default)]
        prism: Pentaprism,
        /// The face-up mirror (P top, M top or the liquid horizon).
        mirror: Mirror,
    },
    /// A target point seen from the station (F, or the other station of a mutual sighting).
    Point {
        /// Station position in L, m.
        from: [f64; 3],
        /// Target position in L, m.
        to: [f64; 3],
    },
    /// A fixed direction in L.
    Fixed {
        /// The direction (normalized on use).
        direction: [f64; 3],
    },
}

impl SightingSpec {
    /// The sighting on the bench `truth`.
    pub fn build(&self, truth: &BenchTruth) -> Sighting {
        match self {
            SightingSpec::Autocollimation { mirror } => {
                Sighting::autocollimation(truth.clone(), *mirror)
            }
            SightingSpec::Pentaprism { prism, mirror } => {
                Sighting::through_pentaprism(*prism, truth.clone(), *mirror)
            }
            SightingSpec::Point { from, to } => {
                Sighting::point(Vector3::from(*from), Vector3::from(*to))
            }
            SightingSpec::Fixed { direction } => Sighting::fixed(Vector3::from(*direction)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::rot::{as_to_rad, rad_to_as, wrap_pi};
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn dir(az: f64, zenith: f64) -> Vector3<f64> {
        Vector3::new(
            zenith.sin() * az.cos(),
            zenith.sin() * az.sin(),
            -zenith.cos(),
        )
    }

    #[test]
    fn perfect_instrument_reads_azimuth_and_zenith() {
        let e = InstrumentErrors {
            circle_zero: 0.3,
            ..Default::default()
        };
        let d = dir(1.0, 1.4);
        let (hz, v) = observe(&d, Face::I, &e, [0.0; 2]).unwrap();
        assert_relative_eq!(hz, 0.7, epsilon = 1e-12);
        assert_relative_eq!(v, 1.4, epsilon = 1e-12);
        let (hz2, v2) = observe(&d, Face::II, &e, [0.0; 2]).unwrap();
        assert_relative_eq!(hz2, 0.7 + PI, epsilon = 1e-12);
        assert_relative_eq!(v2, TAU - 1.4, epsilon = 1e-12);
    }

    #[test]
    fn collimation_moves_face_one_clockwise() {
        let e = InstrumentErrors {
            collimation: as_to_rad(10.0),
            ..Default::default()
        };
        let (hz, _) = observe(&dir(0.0, FRAC_PI_2), Face::I, &e, [0.0; 2]).unwrap();
        assert_relative_eq!(rad_to_as(wrap_pi(hz)), 10.0, epsilon = 1e-6);
    }

    #[test]
    fn two_face_reduction_recovers_errors() {
        let e = InstrumentErrors {
            collimation: as_to_rad(12.0),
            tilt_axis: as_to_rad(-8.0),
            vertical_index: as_to_rad(5.0),
            ..Default::default()
        };
        let z = 1.2;
        let d = dir(0.4, z);
        let (h1, v1) = observe(&d, Face::I, &e, [0.0; 2]).unwrap();
        let (h2, v2) = observe(&d, Face::II, &e, [0.0; 2]).unwrap();
        let hz_mean = h1 + 0.5 * wrap_pi(h2 - h1 - PI);
        assert!(rad_to_as(wrap_pi(hz_mean - 0.4)).abs() < 0.01);
        let index = 0.5 * (v1 + v2 - TAU);
        assert!(rad_to_as(index - e.vertical_index).abs() < 0.01);
        let ca = 0.5 * wrap_pi(h1 - h2 + PI);
        let expect = e.collimation / z.sin() + e.tilt_axis * z.cos() / z.sin();
        assert!(rad_to_as(ca - expect).abs() < 0.01);
    }

    proptest! {
        #[test]
        fn exact_chain_agrees_with_first_order(
            az in -3.1f64..3.1, elev in -35.0f64..35.0, omega in -3.1f64..3.1,
            c in -20.0f64..20.0, a in -20.0f64..20.0, i in -20.0f64..20.0,
            wx in -14.0f64..14.0, wy in -14.0f64..14.0, face_two in any::<bool>(),
        ) {
            let e = InstrumentErrors {
                circle_zero: omega,
                collimation: as_to_rad(c),
                tilt_axis: as_to_rad(a),
                vertical_index: as_to_rad(i),
                ..Default::default()
            };
            let w = [as_to_rad(wx), as_to_rad(wy)];
            let face = if face_two { Face::II } else { Face::I };
            let d = dir(az, FRAC_PI_2 - elev.to_radians());
            let (hz, v) = observe(&d, face, &e, w).unwrap();
            let (hz1, v1) = observe_first_order(&d, face, &e, w);
            prop_assert!(rad_to_as(wrap_pi(hz - hz1)).abs() < 0.005, "Hz {}", rad_to_as(wrap_pi(hz - hz1)));
            prop_assert!(rad_to_as(wrap_pi(v - v1)).abs() < 0.005, "V {}", rad_to_as(wrap_pi(v - v1)));
            prop_assert_eq!(Face::of_zenith(v), face);
        }
    }

    #[test]
    fn perfect_bench_normals() {
        let t = BenchTruth::default();
        let q = ShaftAngles::default();
        assert_relative_eq!(t.normal(Mirror::PPlusX, &q), Vector3::x(), epsilon = 1e-15);
        assert_relative_eq!(t.normal(Mirror::C1PlusY, &q), Vector3::y(), epsilon = 1e-15);
        assert_relative_eq!(t.normal(Mirror::PTop, &q), -Vector3::z(), epsilon = 1e-15);
        // Positive azimuth is clockwise from above: P +x turns towards starboard.
        let q90 = ShaftAngles {
            beta: FRAC_PI_2,
            ..q
        };
        assert_relative_eq!(
            t.normal(Mirror::PPlusX, &q90),
            Vector3::y(),
            epsilon = 1e-15
        );
    }

    #[test]
    fn level_alignment_reads_ins_pitch() {
        // S3 autocollimating C2 +x reads e = Z̄ − 90° = θ_I (bench-layout §3 step 2).
        let theta = as_to_rad(12.0);
        let t = BenchTruth {
            xi_ins: [0.0, theta, 0.0],
            ..Default::default()
        };
        let s = Sighting::autocollimation(t, Mirror::C2PlusX);
        let d = s.direction(&ShaftAngles::default()).unwrap();
        let (_, z) = ideal_angles(&d, 0.0);
        assert_relative_eq!(z - FRAC_PI_2, theta, epsilon = 1e-12);
    }

    #[test]
    fn pitch_sweep_cone_radius_is_trunnion_tilt() {
        // The C1 +y normal turns about the pitch axis on a cone of radius |(i, σ − κ)|.
        let (kappa, i) = (as_to_rad(3.0), as_to_rad(-4.0));
        let t = BenchTruth {
            pitch: [kappa, i],
            ..Default::default()
        };
        let n = pitch_axis(kappa, i);
        for th in [-1.3, 0.0, 0.9] {
            let m = t.normal(
                Mirror::C1PlusY,
                &ShaftAngles {
                    theta: th,
                    ..Default::default()
                },
            );
            let ang = m.dot(&n).clamp(-1.0, 1.0).acos();
            assert_relative_eq!(rad_to_as(ang), rad_to_as(kappa.hypot(i)), epsilon = 1e-6);
        }
    }

    #[test]
    fn pentaprism_sends_level_beam_down_onto_liquid_horizon() {
        let p = Pentaprism::default();
        let d = p.line_of_sight(&Vector3::z());
        assert_relative_eq!(d, Vector3::x(), epsilon = 1e-15);
        // Constant deviation: turning the prism in its principal plane (about d0 × z) leaves d
        // unchanged...
        let rolled = Pentaprism {
            misorientation: [0.0, as_to_rad(300.0), 0.0],
            ..p
        };
        let d2 = rolled.line_of_sight(&Vector3::z());
        assert!(rad_to_as((d2 - d).norm()) < 0.01);
        // ...while the deviation error tilts the line of sight by δ.
        let dev = Pentaprism {
            deviation: as_to_rad(5.0),
            ..p
        };
        let d3 = dev.line_of_sight(&Vector3::z());
        assert_relative_eq!(rad_to_as(d3.z.asin().abs()), 5.0, epsilon = 1e-6);
    }

    #[test]
    fn compensator_resolves_tilt_along_the_sight() {
        let (cross, length) = compensator_reading([1e-5, 0.0], 0.0, 0.0);
        assert_relative_eq!(length, 1e-5);
        assert_relative_eq!(cross, 0.0);
        let (cross, length) = compensator_reading([1e-5, 0.0], 0.0, FRAC_PI_2);
        assert_relative_eq!(length, 0.0, epsilon = 1e-20);
        assert_relative_eq!(cross, 1e-5);
    }
}
