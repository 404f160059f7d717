//! The kinematic prior under a network: T⁺ more input channels after the History's 2·T⁻, the
//! kinematic roll-out's probability of another agent in each cell at each future frame
//! ([`Kinematic::allo_planes`]). `sim-server export --prior` stores inputs as bytes, so the
//! prior is quantised to 1/[`LEVELS`] steps; the agent feeds the network the same steps as
//! floats, and the network sees the same numbers in training and on the road.

use crate::kinematic::{Kinematic, KinematicError};
use mate_wire::defaults::T_FUTURE;

/// Channels the prior adds to the input.
pub const CHANNELS: usize = T_FUTURE;

/// Steps of the quantised probability: a stored byte b means b / LEVELS.
pub const LEVELS: f32 = 255.0;

/// The prior of `history` (the History's input tensor, [2·T⁻, S, S]) as bytes, [T⁺, S, S],
/// each round(p · LEVELS).
pub fn bytes(k: &Kinematic, history: &[f32], out: &mut [u8]) -> Result<(), KinematicError> {
    let mut planes = vec![0f32; out.len()];
    k.allo_planes(history, &mut planes)?;
    for (b, p) in out.iter_mut().zip(&planes) {
        *b = quantise(*p);
    }
    Ok(())
}

/// The same prior as the network reads it: each byte of [`bytes`] over LEVELS.
pub fn floats(k: &Kinematic, history: &[f32], out: &mut [f32]) -> Result<(), KinematicError> {
    k.allo_planes(history, out)?;
    for p in out.iter_mut() {
        *p = f32::from(quantise(*p)) / LEVELS;
    }
    Ok(())
}

fn quantise(p: f32) -> u8 {
    (p.clamp(0.0, 1.0) * LEVELS).round() as u8
}

#[cfg(test)]
mod tests {
    use super::*;
    use mate_wire::BevGrid;
    use mate_wire::Pose2;
    use mate_wire::defaults::{FRAME_DT, T_PAST};
    use mate_wire::history::{History, input_channels};

    #[test]
    fn the_bytes_and_the_floats_are_the_same_steps() {
        let grid = BevGrid::default();
        let mut h = History::new(grid, T_PAST, 4.5, 1.8);
        for k in 0..T_PAST {
            let mut hits = vec![0u8; grid.cells()];
            // A car's near face 11 m to the right, crossing at 8 m/s.
            grid.fill_box(
                &Pose2::new(11.35, -14.0 + 4.0 * k as f64, 0.0),
                0.5,
                4.5,
                1,
                &mut hits,
            );
            h.push(Pose2::default(), &hits);
        }
        let mut input = vec![0f32; input_channels(T_PAST) * grid.cells()];
        h.write_input(&mut input);
        let k = Kinematic::new(grid, T_PAST, FRAME_DT);
        let mut b = vec![0u8; CHANNELS * grid.cells()];
        let mut f = vec![0f32; CHANNELS * grid.cells()];
        bytes(&k, &input, &mut b).unwrap();
        floats(&k, &input, &mut f).unwrap();
        assert!(
            b.iter().any(|&v| v > 128),
            "the crossing car is in the prior"
        );
        for (b, f) in b.iter().zip(&f) {
            assert_eq!(f32::from(*b) / LEVELS, *f);
        }
    }
}
