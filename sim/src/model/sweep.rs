//! The paper's section-5 sweep (docs/method/error-model.md §7): θ from −80° to +80°, the INS azimuth turning
//! clockwise and the star azimuth counter-clockwise, `β = +s`, `γ = −s`, `s = k (θ + 80°)`.

use super::chain::{Chain, NavErrors, Pose};

/// An azimuth schedule tied to the pitch sweep.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Schedule {
    /// A short name for plots and tables ("A", "B").
    pub name: String,
    /// `k` in `s = k (θ − θ_start)`: 1 gives 0…160° (schedule A), 2.25 a full turn (schedule B).
    pub turns_scale: f64,
    /// Sign of β relative to `s` (+1: the INS turns clockwise).
    #[serde(default = "plus_one")]
    pub beta_sign: f64,
    /// Sign of γ relative to `s` (−1: the star azimuth turns counter-clockwise).
    #[serde(default = "minus_one")]
    pub gamma_sign: f64,
}

fn plus_one() -> f64 {
    1.0
}
fn minus_one() -> f64 {
    -1.0
}

impl Schedule {
    /// Schedule A of docs/method/error-model.md §7.1.
    pub fn a() -> Self {
        Schedule {
            name: "A".into(),
            turns_scale: 1.0,
            beta_sign: 1.0,
            gamma_sign: -1.0,
        }
    }

    /// Schedule B: both azimuths make a full turn over the pitch sweep.
    pub fn b() -> Self {
        Schedule {
            name: "B".into(),
            turns_scale: 2.25,
            ..Self::a()
        }
    }
}

/// The pitch grid of a sweep: `n` points from `from_deg` to `to_deg`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PitchGrid {
    /// First pitch, degrees.
    pub from_deg: f64,
    /// Last pitch, degrees.
    pub to_deg: f64,
    /// Number of points (at least 2).
    pub n: usize,
}

impl Default for PitchGrid {
    fn default() -> Self {
        PitchGrid {
            from_deg: -80.0,
            to_deg: 80.0,
            n: 161,
        }
    }
}

impl PitchGrid {
    /// The pitch values in degrees.
    pub fn thetas_deg(&self) -> Vec<f64> {
        let n = self.n.max(2);
        (0..n)
            .map(|k| self.from_deg + (self.to_deg - self.from_deg) * k as f64 / (n - 1) as f64)
            .collect()
    }

    /// The poses of this grid under `schedule`.
    pub fn poses(&self, schedule: &Schedule) -> Vec<Pose> {
        self.thetas_deg()
            .into_iter()
            .map(|t| {
                let s = schedule.turns_scale * (t - self.from_deg);
                Pose::from_deg(schedule.beta_sign * s, schedule.gamma_sign * s, t)
            })
            .collect()
    }
}

/// The worst values of a sweep (radians).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SweepMax {
    /// max |e_B,D|: heading transferred to the INS.
    pub heading_to_ins: f64,
    /// max hypot(e_A,N, e_A,E): level transferred to the star sensor.
    pub level_to_star: f64,
}

/// Evaluate the nav-frame errors along a list of poses and keep the worst heading and level.
pub fn sweep_max(chain: &Chain, poses: &[Pose]) -> SweepMax {
    poses.iter().fold(SweepMax::default(), |m, pose| {
        let e: NavErrors = chain.nav_errors(pose);
        SweepMax {
            heading_to_ins: m.heading_to_ins.max(e.heading_to_ins().abs()),
            level_to_star: m.level_to_star.max(e.level_to_star()),
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::chain::{Carrier, ParamsArcsec};
    use crate::model::rot::rad_to_as;

    fn paper_chain(carrier: [f64; 3]) -> Chain {
        let p = ParamsArcsec {
            eps_beta_as: [0.0, 6.0],
            eps_gamma_as: [0.0, 5.0],
            eps_theta_as: [0.0, 7.0],
            ..Default::default()
        };
        Chain::new(&p.to_rad(), &Carrier::from_deg(carrier))
    }

    #[test]
    fn grid_is_the_papers() {
        let t = PitchGrid::default().thetas_deg();
        assert_eq!(t.len(), 161);
        assert_eq!(t[0], -80.0);
        assert_eq!(t[160], 80.0);
        assert!((t[80]).abs() < 1e-12);
        let poses = PitchGrid::default().poses(&Schedule::b());
        assert!((poses[160].beta.to_degrees() - 360.0).abs() < 1e-9);
        assert!((poses[160].gamma.to_degrees() + 360.0).abs() < 1e-9);
    }

    #[test]
    fn reproduces_section_7_2_numbers() {
        // docs/method/error-model.md §7.2, exact model.
        let grid = PitchGrid::default();
        let a = sweep_max(&paper_chain([0.0; 3]), &grid.poses(&Schedule::a()));
        let b = sweep_max(&paper_chain([0.0; 3]), &grid.poses(&Schedule::b()));
        assert!((rad_to_as(a.heading_to_ins) - 6.894).abs() < 1e-3);
        assert!((rad_to_as(b.heading_to_ins) - 6.894).abs() < 1e-3);
        assert!((rad_to_as(a.level_to_star) - 11.31).abs() < 0.01);
        assert!((rad_to_as(b.level_to_star) - 12.86).abs() < 0.01);
        // Carrier tilt couples level into heading (Fig. 7).
        for (tilt, ea, eb) in [(10.0, 7.70, 8.20), (20.0, 8.24, 9.60), (30.0, 8.41, 10.41)] {
            let ca = sweep_max(&paper_chain([tilt, tilt, 0.0]), &grid.poses(&Schedule::a()));
            let cb = sweep_max(&paper_chain([tilt, tilt, 0.0]), &grid.poses(&Schedule::b()));
            assert!(
                (rad_to_as(ca.heading_to_ins) - ea).abs() < 0.01,
                "A {tilt}: {}",
                rad_to_as(ca.heading_to_ins)
            );
            assert!(
                (rad_to_as(cb.heading_to_ins) - eb).abs() < 0.01,
                "B {tilt}: {}",
                rad_to_as(cb.heading_to_ins)
            );
        }
    }
}
