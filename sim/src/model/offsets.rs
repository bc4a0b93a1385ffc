//! The theodolite calibrations of docs/method/error-model.md §6: ΔH by mutual sighting (eq. 1 with its wrap
//! rule) and the level offsets ρx, ρy from cube-normal elevations.

use super::rot::wrap_deg;

/// Eq. 1 with the wrap rule: `ΔH_(1) = 180° − (H1 + 360° − H2)` with `H1, H2` reduced to
/// `[0°, 360°)` first and the result wrapped to `(−180°, 180°]`. Degrees in, degrees out.
///
/// `ΔH_(1)` is the INS-normal azimuth minus the star-normal azimuth (clockwise circles); the
/// FRD chain uses `ΔH_z = −ΔH_(1)`.
pub fn delta_h_eq1(h1_deg: f64, h2_deg: f64) -> f64 {
    let h1 = h1_deg.rem_euclid(360.0);
    let h2 = h2_deg.rem_euclid(360.0);
    wrap_deg(180.0 - (h1 + 360.0 - h2))
}

/// Eq. 1 when the circles were not zeroed on the mirrors: `H_k = (mutual − mirror) mod 360°` first.
pub fn delta_h_from_raw(h1_mirror: f64, h1_mutual: f64, h2_mirror: f64, h2_mutual: f64) -> f64 {
    delta_h_eq1(
        (h1_mutual - h1_mirror).rem_euclid(360.0),
        (h2_mutual - h2_mirror).rem_euclid(360.0),
    )
}

/// The level offsets `(ρx, ρy)` from the elevations of the forward (x) and starboard (y) normals of
/// the INS cube and the star cube (any consistent unit):
/// `ρy = Vx_star − Vx_ins` (a rotation about y raises the x normal),
/// `ρx = −(Vy_star − Vy_ins)` (a positive roll lowers the starboard normal).
pub fn level_offsets(vx_ins: f64, vx_star: f64, vy_ins: f64, vy_star: f64) -> (f64, f64) {
    (-(vy_star - vy_ins), vx_star - vx_ins)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::rot::{as_to_rad, rad_to_as, rx, ry};
    use proptest::prelude::*;

    #[test]
    fn worked_examples_of_section_6() {
        assert!((delta_h_eq1(359.995, 180.0) * 3600.0 - 18.0).abs() < 1e-6);
        assert!((delta_h_eq1(270.0, 90.003) * 3600.0 - 10.8).abs() < 1e-6);
    }

    #[test]
    fn wrap_cases() {
        // Unreduced inputs give the same answer as reduced ones.
        assert!((delta_h_eq1(-0.005, 540.0) - delta_h_eq1(359.995, 180.0)).abs() < 1e-9);
        // Exactly half a turn maps to +180, never -180.
        assert_eq!(delta_h_eq1(0.0, 0.0), 180.0);
        assert_eq!(delta_h_eq1(180.0, 180.0), 180.0);
        // Symmetric small offsets.
        assert!((delta_h_eq1(10.0, 190.001) * 3600.0 - 3.6).abs() < 1e-6);
        assert!((delta_h_eq1(10.001, 190.0) * 3600.0 + 3.6).abs() < 1e-6);
    }

    #[test]
    fn raw_readings_are_reduced_against_the_mirror_zero() {
        let zeroed = delta_h_eq1(359.995, 180.0);
        let raw = delta_h_from_raw(12.0, 12.0 + 359.995 - 360.0, 200.0, 20.0);
        assert!((raw - zeroed).abs() < 1e-9);
    }

    #[test]
    fn level_offsets_recover_eq16_rotations() {
        // A star frame offset from the INS frame by R_x(ρx) R_y(ρy): elevation of a body normal
        // v is asin(-v_D) in the level frame, with the body axes in the level frame = rows of C.
        let (rho_x, rho_y) = (as_to_rad(40.0), as_to_rad(-25.0));
        let c = rx(rho_x) * ry(rho_y);
        let elev = |row: usize| (-c[(row, 2)]).asin();
        let (gx, gy) = level_offsets(0.0, elev(0), 0.0, elev(1));
        assert!((rad_to_as(gx) - 40.0).abs() < 1e-3, "{}", rad_to_as(gx));
        assert!((rad_to_as(gy) + 25.0).abs() < 1e-3, "{}", rad_to_as(gy));
    }

    proptest! {
        #[test]
        fn eq1_result_in_half_open_range(h1 in -1000.0f64..1000.0, h2 in -1000.0f64..1000.0) {
            let d = delta_h_eq1(h1, h2);
            prop_assert!(d > -180.0 && d <= 180.0);
            // And it is H2 − H1 − 180° modulo 360°.
            let k = (d - (h2 - h1 - 180.0)) / 360.0;
            prop_assert!((k - k.round()).abs() < 1e-9);
        }
    }
}
