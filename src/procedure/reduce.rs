//! The reductions of docs/method/bench-layout.md §2–§3: from two-face theodolite readings to the quantities
//! of each procedure step. Pure functions, radians throughout.

use nalgebra::{Matrix3, Vector3};
use shaftcal_sim::model::offsets::delta_h_from_raw;
use shaftcal_sim::model::rot::{euler_hpr, rodrigues, wrap_2pi, wrap_pi};

/// One sighting reduced over a face pair (docs/method/bench-layout.md §2.1).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Reduced {
    /// `Hz̄ = Hz_I + ½ wrap(Hz_II − Hz_I − 180°)`, in [0, 2π).
    pub hz: f64,
    /// `Z̄ = ½ (V_I − V_II + 360°)`.
    pub zenith: f64,
    /// `½ wrap(Hz_I − Hz_II + 180°) = c / sin Z + a cot Z` (consistency check).
    pub collimation_term: f64,
    /// `½ (V_I + V_II − 360°) = i` (consistency check).
    pub index: f64,
}

impl Reduced {
    /// Reduce face I `(hz1, v1)` and face II `(hz2, v2)` readings.
    pub fn from_faces(hz1: f64, v1: f64, hz2: f64, v2: f64) -> Self {
        use std::f64::consts::{PI, TAU};
        Reduced {
            hz: wrap_2pi(hz1 + 0.5 * wrap_pi(hz2 - hz1 - PI)),
            zenith: 0.5 * (v1 - v2 + TAU),
            collimation_term: 0.5 * wrap_pi(hz1 - hz2 + PI),
            index: 0.5 * wrap_pi(v1 + v2 - TAU),
        }
    }

    /// Elevation of the autocollimated normal, `e = Z̄ − 90°` (§2.3).
    pub fn normal_elevation(&self) -> f64 {
        self.zenith - std::f64::consts::FRAC_PI_2
    }

    /// The mean of several reduced sightings of the same target (sets).
    pub fn mean(sets: &[Reduced]) -> Option<Reduced> {
        let first = sets.first()?;
        let n = sets.len() as f64;
        let mut hz = 0.0;
        let (mut z, mut c, mut i) = (0.0, 0.0, 0.0);
        for s in sets {
            hz += wrap_pi(s.hz - first.hz);
            z += s.zenith;
            c += s.collimation_term;
            i += s.index;
        }
        Some(Reduced {
            hz: wrap_2pi(first.hz + hz / n),
            zenith: z / n,
            collimation_term: c / n,
            index: i / n,
        })
    }
}

/// Step 1: the INS heading offset `ψ̂_I = wrap(Hz̄_P − Hz̄_F − 180°) + A_F`.
pub fn ins_heading(p_plus_x: &Reduced, target_f: &Reduced, a_f: f64) -> f64 {
    wrap_pi(p_plus_x.hz - target_f.hz - std::f64::consts::PI) + a_f
}

/// Step 2: INS pitch and roll from the C2 +x and +y normals:
/// `θ̂_I = Z̄_x − 90°`, `φ̂_I = asin(−sin(Z̄_y − 90°) / cos θ̂_I)`.
pub fn ins_level(c2_x: &Reduced, c2_y: &Reduced) -> (f64, f64) {
    let theta = c2_x.normal_elevation();
    let phi = (-(c2_y.normal_elevation()).sin() / theta.cos())
        .clamp(-1.0, 1.0)
        .asin();
    (theta, phi)
}

/// Step 4: `ΔH_(1)` (eq. 1 with its wrap rule, circles not zeroed), radians.
pub fn delta_h(
    s1_on_p: &Reduced,
    s1_on_s2: &Reduced,
    s2_on_c1: &Reduced,
    s2_on_s1: &Reduced,
) -> f64 {
    delta_h_from_raw(
        s1_on_p.hz.to_degrees(),
        s1_on_s2.hz.to_degrees(),
        s2_on_c1.hz.to_degrees(),
        s2_on_s1.hz.to_degrees(),
    )
    .to_radians()
}

/// Step 5: the frame of a cube from the azimuth `a` of its x normal and the elevations of its
/// x and y normals, with squareness `sigma` (docs/method/bench-layout.md §3, `F(A, e_x, e_y, σ)`). Rows are the
/// frame's axes in L.
pub fn cube_frame(a: f64, e_x: f64, e_y: f64, sigma: f64) -> Matrix3<f64> {
    let x = Vector3::new(e_x.cos() * a.cos(), e_x.cos() * a.sin(), -e_x.sin());
    let u1 = Vector3::new(-a.sin(), a.cos(), 0.0);
    let z0 = x.cross(&u1);
    let sin_eys = (e_y.sin() - sigma.sin() * e_x.sin()) / sigma.cos();
    let zeta = (-sin_eys / e_x.cos()).clamp(-1.0, 1.0).asin();
    let y = u1 * zeta.cos() + z0 * zeta.sin();
    let z = x.cross(&y);
    Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()])
}

/// The gimbal-base offsets of eq. 16, radians.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Offsets {
    /// ρx.
    pub rho_x: f64,
    /// ρy.
    pub rho_y: f64,
    /// ΔH_z = −ΔH_(1) (clockwise, FRD).
    pub dh_z: f64,
}

/// Step 5, exact reduction: `C_L^I = F(0, e_x2, e_y2, 0)`, `C_L^g = F(−ΔH_(1), e_x1, e_y1, σ_xy)`,
/// and the offsets are the 3-2-1 angles of `C_I^g = C_L^g (C_L^I)ᵀ`.
pub fn offsets(dh1: f64, e_x2: f64, e_y2: f64, e_x1: f64, e_y1: f64, sigma_xy: f64) -> Offsets {
    let c_l_i = cube_frame(0.0, e_x2, e_y2, 0.0);
    let c_l_g = cube_frame(-dh1, e_x1, e_y1, sigma_xy);
    let (dh_z, rho_y, rho_x) = euler_hpr(&(c_l_g * c_l_i.transpose()));
    Offsets { rho_x, rho_y, dh_z }
}

/// `R2(a) = [[cos a, −sin a], [sin a, cos a]]` applied to `v`.
pub fn r2(a: f64, v: [f64; 2]) -> [f64; 2] {
    let (s, c) = a.sin_cos();
    [c * v[0] - s * v[1], s * v[0] + c * v[1]]
}

/// Steps 6 and 7: a reading through a nominal pentaprism at input azimuth `a_p`, mapped to the
/// tilt components `u = (atan2(ν_x, ν_z), atan2(ν_y, ν_z))` of the mirror's downward normal line.
/// `hz_ref` is the reduced Hz of the first sweep station.
pub fn pentaprism_u(r: &Reduced, hz_ref: f64, a_p: f64) -> [f64; 2] {
    let az = a_p + wrap_pi(r.hz - hz_ref);
    let el = std::f64::consts::FRAC_PI_2 - r.zenith;
    let d = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), -el.sin());
    // The nominal prism turns the horizontal beam at a_p by 90° about d0 × z (active).
    let d0 = Vector3::new(a_p.cos(), a_p.sin(), 0.0);
    let axis = d0.cross(&Vector3::z()).normalize();
    let r_p0 = rodrigues(&axis, std::f64::consts::FRAC_PI_2).transpose();
    let nu = r_p0 * d;
    [nu.x.atan2(nu.z), nu.y.atan2(nu.z)]
}

/// Step 8: the end-face reading `p = (−e, −δA)` with `δA = wrap(Hz̄ − Hz̄_1)`.
pub fn end_face_p(r: &Reduced, hz_first: f64) -> [f64; 2] {
    [-r.normal_elevation(), -wrap_pi(r.hz - hz_first)]
}

#[cfg(test)]
mod tests {
    use super::*;
    use shaftcal_sim::bench::ShaftAngles;
    use shaftcal_sim::model::rot::{as_to_rad, rad_to_as};
    use shaftcal_sim::theodolite::{
        BenchTruth, Face, InstrumentErrors, Mirror, Pentaprism, Sighting, observe,
    };

    fn instrument(k: f64) -> InstrumentErrors {
        InstrumentErrors {
            circle_zero: 0.7 * k + 0.2,
            collimation: as_to_rad(8.0 * k),
            tilt_axis: as_to_rad(-6.0 + k),
            vertical_index: as_to_rad(12.0 - 3.0 * k),
            ..Default::default()
        }
    }

    fn read(s: &Sighting, q: &ShaftAngles, e: &InstrumentErrors) -> Reduced {
        let d = s.direction(q).unwrap();
        let (h1, v1) = observe(&d, Face::I, e, [0.0; 2]).unwrap();
        let (h2, v2) = observe(&d, Face::II, e, [0.0; 2]).unwrap();
        Reduced::from_faces(h1, v1, h2, v2)
    }

    fn truth() -> BenchTruth {
        BenchTruth {
            xi_ins: [as_to_rad(40.0), as_to_rad(-25.0), as_to_rad(90.0)],
            t_beta: [as_to_rad(4.0), as_to_rad(-6.0)],
            calib: [as_to_rad(35.0), as_to_rad(-20.0), 0.6f64.to_radians()],
            t_gamma: [as_to_rad(-3.0), as_to_rad(5.0)],
            pitch: [as_to_rad(2.5), as_to_rad(7.0)],
            sigma_xy: as_to_rad(2.0),
            mu_m: [as_to_rad(10.0), as_to_rad(-5.0)],
            ..Default::default()
        }
    }

    #[test]
    fn face_pair_removes_collimation_and_index() {
        let e = instrument(1.0);
        let d = Vector3::new(0.3, -0.9, 0.05).normalize();
        let (h1, v1) = observe(&d, Face::I, &e, [0.0; 2]).unwrap();
        let (h2, v2) = observe(&d, Face::II, &e, [0.0; 2]).unwrap();
        let r = Reduced::from_faces(h1, v1, h2, v2);
        let az = d.y.atan2(d.x);
        let z = (-d.z).acos();
        assert!(rad_to_as(wrap_pi(r.hz - (az - e.circle_zero))).abs() < 1e-3);
        assert!(rad_to_as(r.zenith - z).abs() < 1e-3);
        assert!(rad_to_as(r.index - e.vertical_index).abs() < 1e-3);
    }

    #[test]
    fn steps_1_2_4_5_recover_the_truth() {
        let t = truth();
        let q = ShaftAngles::default();
        let s1 = Vector3::new(1.5, 0.0, -0.30);
        let s2 = Vector3::new(6.0, 1.15, -0.80);
        let f = Vector3::new(12.0, 0.0, -0.30);
        let (e1, e2, e3) = (instrument(0.0), instrument(1.0), instrument(2.0));
        // Step 1.
        let on_f = read(&Sighting::point(s1, f), &q, &e1);
        let on_p = read(
            &Sighting::autocollimation(t.clone(), Mirror::PPlusX),
            &q,
            &e1,
        );
        let psi = ins_heading(&on_p, &on_f, 0.0);
        assert!(
            rad_to_as(psi - t.xi_ins[2]).abs() < 0.01,
            "{}",
            rad_to_as(psi)
        );
        // Step 2.
        let c2x = read(
            &Sighting::autocollimation(t.clone(), Mirror::C2PlusX),
            &q,
            &e3,
        );
        let c2y = read(
            &Sighting::autocollimation(t.clone(), Mirror::C2PlusY),
            &q,
            &e3,
        );
        let (theta, phi) = ins_level(&c2x, &c2y);
        assert!(
            rad_to_as(theta - t.xi_ins[1]).abs() < 0.01,
            "{}",
            rad_to_as(theta)
        );
        assert!(
            rad_to_as(phi - t.xi_ins[0]).abs() < 0.01,
            "{}",
            rad_to_as(phi)
        );
        // Step 4.
        let s1_mut = read(&Sighting::point(s1, s2), &q, &e1);
        let s2_c1 = read(
            &Sighting::autocollimation(t.clone(), Mirror::C1PlusX),
            &q,
            &e2,
        );
        let s2_mut = read(&Sighting::point(s2, s1), &q, &e2);
        let dh1 = delta_h(&on_p, &s1_mut, &s2_c1, &s2_mut);
        assert!(
            rad_to_as(-dh1 - t.calib[2]).abs() < 0.05,
            "{}",
            rad_to_as(-dh1 - t.calib[2])
        );
        // Step 5.
        let c1y = read(
            &Sighting::autocollimation(t.clone(), Mirror::C1PlusY),
            &q,
            &e2,
        );
        let o = offsets(
            dh1,
            c2x.normal_elevation(),
            c2y.normal_elevation(),
            s2_c1.normal_elevation(),
            c1y.normal_elevation(),
            t.sigma_xy,
        );
        assert!(
            rad_to_as(o.rho_x - t.calib[0]).abs() < 0.05,
            "rho_x {}",
            rad_to_as(o.rho_x)
        );
        assert!(
            rad_to_as(o.rho_y - t.calib[1]).abs() < 0.05,
            "rho_y {}",
            rad_to_as(o.rho_y)
        );
        assert!(rad_to_as(o.dh_z - t.calib[2]).abs() < 0.05);
    }

    #[test]
    fn step_6_pentaprism_readings_follow_the_circle_model() {
        // u(β) = c + R2(β) r with r = R2(ψ_I)(μ_P − t_β).
        let t = truth();
        let e = instrument(0.5);
        let prism = Pentaprism::default();
        let s = Sighting::through_pentaprism(prism, t.clone(), Mirror::PTop);
        let at = |beta: f64| ShaftAngles {
            beta,
            ..Default::default()
        };
        let first = read(&s, &at(0.0), &e);
        let r_expected = r2(t.xi_ins[2], [-t.t_beta[0], -t.t_beta[1]]);
        let u0 = pentaprism_u(&first, first.hz, 0.0);
        let u180 = pentaprism_u(&read(&s, &at(std::f64::consts::PI), &e), first.hz, 0.0);
        // u(180°) − u(0) = (R2(π) − I) r = −2 r.
        for k in 0..2 {
            assert!(
                rad_to_as(u180[k] - u0[k] + 2.0 * r_expected[k]).abs() < 0.01,
                "{k}: {} vs {}",
                rad_to_as(u180[k] - u0[k]),
                rad_to_as(-2.0 * r_expected[k])
            );
        }
    }

    #[test]
    fn step_8_end_face_readings_follow_the_circle_model() {
        // p(θ) = c + R2(θ) r with r = (−i, σ_xy − κ).
        let t = truth();
        let e = instrument(1.5);
        let s = Sighting::autocollimation(t.clone(), Mirror::C1PlusY);
        let at = |theta: f64| ShaftAngles {
            theta,
            ..Default::default()
        };
        let first = read(&s, &at(0.0), &e);
        let p0 = end_face_p(&first, first.hz);
        let th = 80f64.to_radians();
        let pt = end_face_p(&read(&s, &at(th), &e), first.hz);
        let r = [-t.pitch[1], t.sigma_xy - t.pitch[0]];
        let rr = r2(th, r);
        for k in 0..2 {
            let want = rr[k] - r[k];
            assert!(
                rad_to_as(pt[k] - p0[k] - want).abs() < 0.02,
                "{k}: {} vs {}",
                rad_to_as(pt[k] - p0[k]),
                rad_to_as(want)
            );
        }
    }
}
