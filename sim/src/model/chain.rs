//! The corrected transfer chain (docs/method/error-model.md §3–§4, eq. 17 corrected) and the transfer errors
//! in both directions.
//!
//! `P = C_b^s = C_h^s(θ) C_g^h(γ) C_{c'}^g C_c^{c'} C_I^c C_b^I(β)`, `C_b^I = R(n_β, β)ᵀ`,
//! `C_I^c = exp(-[μ_I×])`, `C_{c'}^g = exp(-[μ_s×])`, `C_c^{c'} = R_x(ρx) R_y(ρy) R_z(ΔH_z)`.
//! The nominal chain `P̂` has zero tilts and zero mounts; the calibration offsets are known and
//! appear in both.

use nalgebra::{Matrix3, Vector3};

use super::rot::{
    as_to_rad, dcm_from_rph, euler_hpr, exp_neg_skew, log_neg_skew, rad_to_as, rodrigues_sc, rx,
    ry, rz, wrap_pi,
};
use super::shaft::{ShaftKind, azimuth_axis, pitch_axis};

/// The error sources of the chain, radians.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ChainParams {
    /// INS azimuth shaft tilt `t_β = (t1, t2)`.
    pub eps_beta: [f64; 2],
    /// Star azimuth shaft tilt `t_γ`.
    pub eps_gamma: [f64; 2],
    /// Star pitch shaft tilt `(κ, i)`.
    pub eps_theta: [f64; 2],
    /// INS case mount residual `μ_I` (rotation vector, `C_I^c = exp(-[μ_I×])`).
    pub mount_ins: Vector3<f64>,
    /// Star reference mount residual `μ_s` (`C_{c'}^g = exp(-[μ_s×])`).
    pub mount_star: Vector3<f64>,
    /// The known calibration offsets of eq. 16.
    pub calib: Calib,
}

/// The known calibration offsets of eq. 16, radians: `C_c^{c'} = R_x(ρx) R_y(ρy) R_z(ΔH_z)`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Calib {
    /// ρx, roll offset.
    pub rho_x: f64,
    /// ρy, pitch offset.
    pub rho_y: f64,
    /// ΔH_z: the clockwise (FRD) azimuth rotation from the INS frame to the star frame,
    /// `ΔH_z = -ΔH_(1)` of eq. 1 (docs/method/error-model.md §3).
    pub dh_z: f64,
}

impl Calib {
    /// `C_c^{c'}`.
    pub fn dcm(&self) -> Matrix3<f64> {
        rx(self.rho_x) * ry(self.rho_y) * rz(self.dh_z)
    }
}

/// The same parameters in the units of the JSON interfaces and the configuration files:
/// arcseconds, with `calib = [rho_x_as, rho_y_as, dH_z_deg]` (docs/method/model-eval.md).
/// Missing fields are zero; unknown fields are refused so that a typo is not silently ignored.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ParamsArcsec {
    /// INS azimuth shaft tilt, arcsec.
    pub eps_beta_as: [f64; 2],
    /// Star azimuth shaft tilt, arcsec.
    pub eps_gamma_as: [f64; 2],
    /// Star pitch shaft tilt (κ, i), arcsec.
    pub eps_theta_as: [f64; 2],
    /// INS mount residual, arcsec.
    pub mount_ins_as: [f64; 3],
    /// Star mount residual, arcsec.
    pub mount_star_as: [f64; 3],
    /// `[rho_x_as, rho_y_as, dH_z_deg]`.
    pub calib: [f64; 3],
}

impl ParamsArcsec {
    /// Convert to radians.
    pub fn to_rad(&self) -> ChainParams {
        let a2 = |v: [f64; 2]| [as_to_rad(v[0]), as_to_rad(v[1])];
        let a3 = |v: [f64; 3]| Vector3::new(as_to_rad(v[0]), as_to_rad(v[1]), as_to_rad(v[2]));
        ChainParams {
            eps_beta: a2(self.eps_beta_as),
            eps_gamma: a2(self.eps_gamma_as),
            eps_theta: a2(self.eps_theta_as),
            mount_ins: a3(self.mount_ins_as),
            mount_star: a3(self.mount_star_as),
            calib: Calib {
                rho_x: as_to_rad(self.calib[0]),
                rho_y: as_to_rad(self.calib[1]),
                dh_z: self.calib[2].to_radians(),
            },
        }
    }
}

/// The static carrier attitude `C_n^c = R_x(roll) R_y(pitch) R_z(heading)`, radians.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Carrier {
    /// Roll.
    pub roll: f64,
    /// Pitch.
    pub pitch: f64,
    /// Heading.
    pub heading: f64,
}

impl Carrier {
    /// From `[roll, pitch, heading]` in degrees (docs/method/model-eval.md `carrier_deg`).
    pub fn from_deg(rph: [f64; 3]) -> Self {
        Carrier {
            roll: rph[0].to_radians(),
            pitch: rph[1].to_radians(),
            heading: rph[2].to_radians(),
        }
    }

    /// `C_n^c`.
    pub fn dcm(&self) -> Matrix3<f64> {
        dcm_from_rph(self.roll, self.pitch, self.heading)
    }
}

/// Shaft angles of one pose with their sines and cosines, so that a sweep evaluated for many
/// parameter draws computes its trigonometry once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// INS azimuth β, radians.
    pub beta: f64,
    /// Star azimuth γ, radians.
    pub gamma: f64,
    /// Star pitch θ, radians.
    pub theta: f64,
    sc: [(f64, f64); 3],
}

impl Pose {
    /// A pose from shaft angles in radians.
    pub fn new(beta: f64, gamma: f64, theta: f64) -> Self {
        Pose {
            beta,
            gamma,
            theta,
            sc: [beta.sin_cos(), gamma.sin_cos(), theta.sin_cos()],
        }
    }

    /// A pose from shaft angles in degrees.
    pub fn from_deg(beta: f64, gamma: f64, theta: f64) -> Self {
        Self::new(beta.to_radians(), gamma.to_radians(), theta.to_radians())
    }
}

/// The two transfer errors as nav-frame rotation vectors (N, E, D), radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavErrors {
    /// INS → CNS: the star attitude predicted from the INS, `C_s^ŝ = P̂ Pᵀ`.
    pub e_a: Vector3<f64>,
    /// CNS → INS: the IMU attitude reconstructed from the star sensor, `C_b^b̂ = P̂ᵀ P`.
    pub e_b: Vector3<f64>,
}

impl NavErrors {
    /// The heading error transferred to the INS, `e_B,D` (Fig. 6).
    pub fn heading_to_ins(&self) -> f64 {
        self.e_b.z
    }

    /// The level error transferred to the star sensor, `hypot(e_A,N, e_A,E)` (Fig. 5).
    pub fn level_to_star(&self) -> f64 {
        self.e_a.x.hypot(self.e_a.y)
    }
}

/// Every output of one chain evaluation, radians (docs/method/model-eval.md `transfer_*`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TransferErrors {
    /// Rotation vectors in the nav frame.
    pub nav: NavErrors,
    /// Euler errors (heading, pitch, roll) of the star frame predicted from the INS.
    pub euler_s: [f64; 3],
    /// Euler errors (heading, pitch, roll) of the IMU frame reconstructed from the star sensor.
    pub euler_b: [f64; 3],
    /// Azimuth and elevation errors of the star boresight `x_s` predicted from the INS.
    pub los_s: [f64; 2],
}

impl TransferErrors {
    /// The same values in arcseconds, in the layout of docs/method/model-eval.md.
    pub fn to_arcsec(&self) -> TransferErrorsArcsec {
        let v3 = |v: Vector3<f64>| [rad_to_as(v.x), rad_to_as(v.y), rad_to_as(v.z)];
        TransferErrorsArcsec {
            e_a_n_as: v3(self.nav.e_a),
            e_b_n_as: v3(self.nav.e_b),
            euler_s_as: self.euler_s.map(rad_to_as),
            euler_b_as: self.euler_b.map(rad_to_as),
            los_s_as: self.los_s.map(rad_to_as),
        }
    }
}

/// [`TransferErrors`] in arcseconds with the field names of docs/method/model-eval.md.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TransferErrorsArcsec {
    /// `eA_n_as`.
    #[serde(rename = "eA_n_as")]
    pub e_a_n_as: [f64; 3],
    /// `eB_n_as`.
    #[serde(rename = "eB_n_as")]
    pub e_b_n_as: [f64; 3],
    /// `euler_s_as`.
    pub euler_s_as: [f64; 3],
    /// `euler_b_as`.
    pub euler_b_as: [f64; 3],
    /// `los_s_as`.
    pub los_s_as: [f64; 2],
}

/// A chain with every pose-independent factor precomputed.
#[derive(Debug, Clone)]
pub struct Chain {
    params: ChainParams,
    n_beta: Vector3<f64>,
    n_gamma: Vector3<f64>,
    n_theta: Vector3<f64>,
    /// `C_{c'}^g C_c^{c'} C_I^c` (true).
    mid_true: Matrix3<f64>,
    /// `C_c^{c'}` (nominal: mounts are zero).
    mid_nominal: Matrix3<f64>,
    /// `C_c^I C_n^c`: the nav-to-INS-case DCM, before the INS shaft.
    case_from_nav: Matrix3<f64>,
}

impl Chain {
    /// Precompute the chain for `params` on a carrier of attitude `carrier`.
    pub fn new(params: &ChainParams, carrier: &Carrier) -> Self {
        let c_i_c = exp_neg_skew(&params.mount_ins);
        let c_c_cp = params.calib.dcm();
        let c_cp_g = exp_neg_skew(&params.mount_star);
        Chain {
            params: *params,
            n_beta: azimuth_axis(params.eps_beta),
            n_gamma: azimuth_axis(params.eps_gamma),
            n_theta: pitch_axis(params.eps_theta[0], params.eps_theta[1]),
            mid_true: c_cp_g * c_c_cp * c_i_c,
            mid_nominal: c_c_cp,
            case_from_nav: c_i_c.transpose() * carrier.dcm(),
        }
    }

    /// The parameters this chain was built from.
    pub fn params(&self) -> &ChainParams {
        &self.params
    }

    /// `C_I^b = R(n_β, β)` (true).
    fn ins_shaft(&self, pose: &Pose) -> Matrix3<f64> {
        let (s, c) = pose.sc[0];
        rodrigues_sc(&self.n_beta, s, c)
    }

    /// The true `P = C_b^s` and `C_I^b` at a pose.
    fn p_true_and_ins(&self, pose: &Pose) -> (Matrix3<f64>, Matrix3<f64>) {
        let c_i_b = self.ins_shaft(pose);
        let (sg, cg) = pose.sc[1];
        let (st, ct) = pose.sc[2];
        let c_g_h = rodrigues_sc(&self.n_gamma, sg, cg);
        let c_h_s = rodrigues_sc(&self.n_theta, st, ct);
        (c_h_s * c_g_h * self.mid_true * c_i_b.transpose(), c_i_b)
    }

    /// The true `P = C_b^s` at a pose.
    pub fn p_true(&self, pose: &Pose) -> Matrix3<f64> {
        self.p_true_and_ins(pose).0
    }

    /// The nominal `P̂` at a pose (zero tilts, zero mounts, known calibration).
    pub fn p_nominal(&self, pose: &Pose) -> Matrix3<f64> {
        let (sb, cb) = pose.sc[0];
        let (sg, cg) = pose.sc[1];
        let (st, ct) = pose.sc[2];
        let rz_b = Matrix3::new(cb, sb, 0.0, -sb, cb, 0.0, 0.0, 0.0, 1.0);
        let rz_g = Matrix3::new(cg, sg, 0.0, -sg, cg, 0.0, 0.0, 0.0, 1.0);
        let ry_t = Matrix3::new(ct, 0.0, -st, 0.0, 1.0, 0.0, st, 0.0, ct);
        ry_t * rz_g * self.mid_nominal * rz_b.transpose()
    }

    /// The true IMU attitude `C_n^b = C_I^b C_c^I C_n^c`.
    pub fn c_n_b(&self, pose: &Pose) -> Matrix3<f64> {
        self.ins_shaft(pose) * self.case_from_nav
    }

    /// The nav-frame transfer errors only: the hot path of sweeps and Monte Carlo draws.
    // Not `#[inline]`: compiled once here, optimised, rather than in every caller's profile.
    pub fn nav_errors(&self, pose: &Pose) -> NavErrors {
        self.nav_errors_with_nominal(pose, &self.p_nominal(pose))
    }

    /// [`Chain::nav_errors`] with the nominal chain `P̂` of the pose precomputed: it depends only
    /// on the pose and the known calibration, so Monte Carlo draws share it.
    #[inline]
    pub fn nav_errors_with_nominal(&self, pose: &Pose, p_hat: &Matrix3<f64>) -> NavErrors {
        let (p, c_i_b) = self.p_true_and_ins(pose);
        let p_hat = *p_hat;
        let c_n_b = c_i_b * self.case_from_nav;
        let c_n_s = p * c_n_b;
        let e_s = log_neg_skew(&(p_hat * p.transpose()));
        let e_b = log_neg_skew(&(p_hat.transpose() * p));
        NavErrors {
            e_a: c_n_s.transpose() * e_s,
            e_b: c_n_b.transpose() * e_b,
        }
    }

    /// Every transfer error of the exact model at a pose.
    pub fn eval(&self, pose: &Pose) -> TransferErrors {
        let (p, c_i_b) = self.p_true_and_ins(pose);
        let p_hat = self.p_nominal(pose);
        let c_n_b = c_i_b * self.case_from_nav;
        let c_n_s = p * c_n_b;
        let e_s = log_neg_skew(&(p_hat * p.transpose()));
        let e_b = log_neg_skew(&(p_hat.transpose() * p));
        let nav = NavErrors {
            e_a: c_n_s.transpose() * e_s,
            e_b: c_n_b.transpose() * e_b,
        };
        let c_n_s_hat = p_hat * c_n_b;
        let c_n_b_hat = p_hat.transpose() * c_n_s;
        TransferErrors {
            nav,
            euler_s: euler_diff(&c_n_s_hat, &c_n_s),
            euler_b: euler_diff(&c_n_b_hat, &c_n_b),
            los_s: los_diff(&c_n_s_hat, &c_n_s),
        }
    }

    /// The first-order closed form of §4 at a pose:
    /// `e_B^c = (R_z(β)ᵀ − I) q_β + μ_I + C_{c'}^c [μ_s + (I − R_z(γ)ᵀ) q_γ + R_z(γ)ᵀ (I − R_y(θ)ᵀ) q_θ]`,
    /// `e_B^n = C_c^n e_B^c`, `e_A^n = −e_B^n`; Euler and LOS errors from the linearised relations of §1
    /// about the nominal frames.
    pub fn eval_first_order(&self, pose: &Pose, carrier: &Carrier) -> TransferErrors {
        let pr = &self.params;
        let q_b = ShaftKind::Azimuth.tilt_vector(pr.eps_beta);
        let q_g = ShaftKind::Azimuth.tilt_vector(pr.eps_gamma);
        let q_t = ShaftKind::Pitch.tilt_vector(pr.eps_theta);
        let rzb_t = rz(pose.beta).transpose();
        let rzg_t = rz(pose.gamma).transpose();
        let ryt_t = ry(pose.theta).transpose();
        let i3 = Matrix3::identity();
        let c_cp_c = pr.calib.dcm().transpose();
        let e_b_c = (rzb_t - i3) * q_b
            + pr.mount_ins
            + c_cp_c * (pr.mount_star + (i3 - rzg_t) * q_g + rzg_t * (i3 - ryt_t) * q_t);
        let c_n_c = carrier.dcm();
        let e_b = c_n_c.transpose() * e_b_c;
        let e_a = -e_b;
        // Linearise about the nominal frames (the difference to the true ones is second order).
        let c_n_b = rz(pose.beta) * c_n_c;
        let c_n_s = self.p_nominal(pose) * c_n_b;
        let los = {
            let (az, el) = los_angles(&c_n_s);
            let b = Vector3::new(c_n_s[(0, 0)], c_n_s[(0, 1)], c_n_s[(0, 2)]);
            let db = e_a.cross(&b);
            let e_az = Vector3::new(-az.sin(), az.cos(), 0.0);
            let e_el = Vector3::new(-el.sin() * az.cos(), -el.sin() * az.sin(), -el.cos());
            [db.dot(&e_az) / el.cos(), db.dot(&e_el)]
        };
        TransferErrors {
            nav: NavErrors { e_a, e_b },
            euler_s: euler_first_order(&c_n_s, &e_a),
            euler_b: euler_first_order(&c_n_b, &e_b),
            los_s: los,
        }
    }
}

/// Wrapped differences, estimate minus truth, of (heading, pitch, roll).
fn euler_diff(est: &Matrix3<f64>, truth: &Matrix3<f64>) -> [f64; 3] {
    let (h1, p1, r1) = euler_hpr(est);
    let (h0, p0, r0) = euler_hpr(truth);
    [wrap_pi(h1 - h0), wrap_pi(p1 - p0), wrap_pi(r1 - r0)]
}

/// Boresight `x_X` of a frame in the nav frame: azimuth `atan2(b_E, b_N)` and elevation
/// `atan2(−b_D, hypot(b_N, b_E))`.
fn los_angles(c_n_x: &Matrix3<f64>) -> (f64, f64) {
    let (bn, be, bd) = (c_n_x[(0, 0)], c_n_x[(0, 1)], c_n_x[(0, 2)]);
    (be.atan2(bn), (-bd).atan2(bn.hypot(be)))
}

fn los_diff(est: &Matrix3<f64>, truth: &Matrix3<f64>) -> [f64; 2] {
    let (a1, e1) = los_angles(est);
    let (a0, e0) = los_angles(truth);
    [wrap_pi(a1 - a0), wrap_pi(e1 - e0)]
}

/// First-order Euler errors (heading, pitch, roll) of a frame from its nav-frame error (§1).
fn euler_first_order(c_n_x: &Matrix3<f64>, e: &Vector3<f64>) -> [f64; 3] {
    let (psi, theta, _) = euler_hpr(c_n_x);
    let (sp, cp) = psi.sin_cos();
    let horiz = cp * e.x + sp * e.y;
    [
        e.z + theta.tan() * horiz,
        -sp * e.x + cp * e.y,
        horiz / theta.cos(),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn paper_params() -> ChainParams {
        ParamsArcsec {
            eps_beta_as: [0.0, 6.0],
            eps_gamma_as: [0.0, 5.0],
            eps_theta_as: [0.0, 7.0],
            ..Default::default()
        }
        .to_rad()
    }

    #[test]
    fn worked_example_paper_th80() {
        // model-eval-examples.json, case paper_th80.
        let chain = Chain::new(&paper_params(), &Carrier::default());
        let out = chain.eval(&Pose::from_deg(160.0, -160.0, 80.0)).to_arcsec();
        let close = |a: &[f64], b: &[f64]| {
            for (x, y) in a.iter().zip(b) {
                assert!((x - y).abs() < 1e-4, "{a:?} vs {b:?}");
            }
        };
        close(
            &out.e_a_n_as,
            &[3.495958638668579, 5.740157880938638, -6.893908151430299],
        );
        close(
            &out.e_b_n_as,
            &[-3.4959586386698542, -5.740157880936227, 6.893908151418381],
        );
        close(
            &out.euler_s_as,
            &[-36.664524014863964, -4.196352357156211, -30.229974115039646],
        );
        close(
            &out.euler_b_as,
            &[6.893942421500331, 6.589650185763871, 1.321987037795334],
        );
        close(&out.los_s_as, &[-36.664524014863964, -4.196352357156211]);
    }

    #[test]
    fn no_error_sources_no_error() {
        let params = ChainParams {
            calib: Calib {
                rho_x: 1e-3,
                rho_y: -2e-3,
                dh_z: 0.4,
            },
            ..Default::default()
        };
        let chain = Chain::new(&params, &Carrier::from_deg([10.0, -5.0, 33.0]));
        let e = chain.eval(&Pose::from_deg(37.0, -100.0, 55.0));
        assert!(e.nav.e_a.norm() < 1e-15 && e.nav.e_b.norm() < 1e-15);
        assert!(e.euler_s.iter().chain(&e.euler_b).all(|x| x.abs() < 1e-12));
    }

    #[test]
    fn heading_to_ins_is_trunnion_times_sin_theta_on_a_level_carrier() {
        // §4: e_D = ε_θ sin θ, independent of β and γ.
        let chain = Chain::new(&paper_params(), &Carrier::default());
        for (b, g, t) in [(0.0, 0.0, 80.0), (90.0, -45.0, 30.0), (300.0, 170.0, -60.0)] {
            let e = chain.nav_errors(&Pose::from_deg(b, g, t));
            let expected = 7.0 * t.to_radians().sin();
            assert!((rad_to_as(e.heading_to_ins()) - expected).abs() < 1e-3);
        }
    }

    #[test]
    fn mount_residual_adds_a_constant_rotation() {
        let params = ChainParams {
            mount_ins: Vector3::new(0.0, 0.0, as_to_rad(20.0)),
            ..Default::default()
        };
        let chain = Chain::new(&params, &Carrier::default());
        for t in [-80.0, 0.0, 45.0] {
            let e = chain.nav_errors(&Pose::from_deg(10.0, 20.0, t));
            assert_relative_eq!(rad_to_as(e.e_b.z), 20.0, epsilon = 1e-6);
        }
    }

    fn small_as(max: f64) -> impl Strategy<Value = f64> {
        -max..max
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]

        /// The exact and first-order chains agree to better than 0.01" for 10" tilts and mounts
        /// and 60" calibration offsets (docs/method/error-model.md §4); Euler and LOS errors to 0.1" (tan²
        /// amplification near 80°). Larger mounts are second order: 60" mounts differ by ~0.02".
        #[test]
        fn first_order_matches_exact(
            tb in prop::array::uniform2(small_as(10.0)),
            tg in prop::array::uniform2(small_as(10.0)),
            tt in prop::array::uniform2(small_as(10.0)),
            mi in prop::array::uniform3(small_as(10.0)),
            ms in prop::array::uniform3(small_as(10.0)),
            rho in prop::array::uniform2(small_as(60.0)),
            dh in -180.0f64..180.0,
            carrier in prop::array::uniform3(-30.0f64..30.0),
            beta in -360.0f64..360.0, gamma in -360.0f64..360.0, theta in -80.0f64..80.0,
        ) {
            let params = ParamsArcsec {
                eps_beta_as: tb, eps_gamma_as: tg, eps_theta_as: tt,
                mount_ins_as: mi, mount_star_as: ms, calib: [rho[0], rho[1], dh],
            }.to_rad();
            let carrier = Carrier::from_deg(carrier);
            let chain = Chain::new(&params, &carrier);
            let pose = Pose::from_deg(beta, gamma, theta);
            let ex = chain.eval(&pose).to_arcsec();
            let fo = chain.eval_first_order(&pose, &carrier).to_arcsec();
            for (a, b) in ex.e_a_n_as.iter().zip(&fo.e_a_n_as).chain(ex.e_b_n_as.iter().zip(&fo.e_b_n_as)) {
                prop_assert!((a - b).abs() < 0.01, "nav {a} vs {b}");
            }
            // Euler angles and the LOS azimuth are singular at the zenith: compare them up to
            // 80° of boresight elevation, as docs/method/error-model.md §4 states its figure.
            let c_n_s = chain.p_true(&pose) * chain.c_n_b(&pose);
            prop_assume!((-c_n_s[(0, 2)]).asin().abs() <= 80f64.to_radians());
            for (a, b) in ex.euler_s_as.iter().zip(&fo.euler_s_as)
                .chain(ex.euler_b_as.iter().zip(&fo.euler_b_as))
                .chain(ex.los_s_as.iter().zip(&fo.los_s_as)) {
                prop_assert!((a - b).abs() < 0.1, "euler/los {a} vs {b}");
            }
        }

        /// e_B = −e_A to first order in the nav frame.
        #[test]
        fn directions_are_opposite(
            tt in prop::array::uniform2(small_as(10.0)),
            beta in -360.0f64..360.0, gamma in -360.0f64..360.0, theta in -80.0f64..80.0,
        ) {
            let params = ParamsArcsec { eps_theta_as: tt, eps_beta_as: [3.0, -4.0], ..Default::default() }.to_rad();
            let chain = Chain::new(&params, &Carrier::default());
            let e = chain.nav_errors(&Pose::from_deg(beta, gamma, theta));
            prop_assert!(rad_to_as((e.e_a + e.e_b).norm()) < 1e-3);
        }

        /// The true chain is orthonormal.
        #[test]
        fn chain_is_orthonormal(
            tb in prop::array::uniform2(small_as(100.0)),
            mi in prop::array::uniform3(small_as(100.0)),
            beta in -7.0f64..7.0, gamma in -7.0f64..7.0, theta in -1.4f64..1.4,
        ) {
            let params = ParamsArcsec { eps_beta_as: tb, mount_ins_as: mi, eps_gamma_as: [tb[1], tb[0]], ..Default::default() }.to_rad();
            let chain = Chain::new(&params, &Carrier::from_deg([5.0, 5.0, 5.0]));
            let p = chain.p_true(&Pose::new(beta, gamma, theta));
            prop_assert!((p * p.transpose() - Matrix3::identity()).norm() < 1e-14);
            prop_assert!((p.determinant() - 1.0).abs() < 1e-14);
        }
    }
}
