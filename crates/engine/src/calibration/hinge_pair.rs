//! Two hinges in series, fitted to a body's motion seen from its parent segment: the ankle
//! (talocrural) over the subtalar joint (§3.1.2's joint localisation, for the one key joint whose
//! child segment turns about a second axis; after van den Bogert, Smith and Nigg 1994, "In vivo
//! determination of the anatomical axes of the ankle joint complex").
//!
//! In: per frame, the positions of the child body's markers in the parent segment's frame (mm;
//! frames where some marker is missing are left out), and a first guess of the proximal axis (a
//! point on it and its direction, e.g. a hinge sphere fit's). Out: the proximal axis as a line
//! in the parent's frame, and the RMS marker residual of the two-hinge model.
//!
//! Model: with q_m marker m's position in a reference frame, frame f puts it at
//! `a1 + R(u1, θ_f) (a2 + R(u2, φ_f) (q_m − a2) − a1)`: the distal axis (a2, u2) turns with the
//! proximal one. A single centre of rotation fitted to such motion lies between the two axes
//! (for an ankle over its subtalar joint, a few mm off the ankle's axis); the proximal axis of
//! this model does not. Where along its axis the joint lies the model cannot say (every point of
//! the axis fits): the caller keeps its own estimate of that.
//!
//! Method: alternation, as bundle adjustment does without a sparse solver: each frame's two
//! angles by Gauss-Newton with the axes fixed, then the twelve axis parameters by damped
//! Gauss-Newton with the angles fixed. Frames where no marker moved 2 mm since the last kept one
//! are dropped first, so a take that stands still most of the time does not drown the motion in
//! noise.

use glam::{DQuat, DVec3};
use nalgebra::{SMatrix, SVector};

/// The fitted proximal axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HingePairFit {
    /// A point of the proximal axis and its unit direction, in the parent's frame.
    pub point: DVec3,
    pub direction: DVec3,
    /// RMS distance of the markers from the model, mm.
    pub residual_rms_mm: f64,
    /// Frames the fit used.
    pub frames: usize,
}

/// A marker must move this far (mm) from the last kept frame for its frame to be kept: frames
/// nearer each other add noise rather than motion (the parent's frame itself is noisy when built
/// from two markers and a joint), and the axis fitted to them drifts; a much larger step leaves
/// too few frames. Chosen by a sweep on the skeleton-driven gym at default realism (see
/// docs/experiments.md).
const MIN_MOTION_MM: f64 = 3.0;
/// Most frames the fit uses (evenly spaced among the kept ones).
const MAX_FRAMES: usize = 1500;
const ROUNDS: usize = 50;

type Axes = [f64; 12];

fn unpack(g: &Axes) -> (DVec3, DVec3, DVec3, DVec3) {
    (DVec3::new(g[0], g[1], g[2]), DVec3::new(g[3], g[4], g[5]), DVec3::new(g[6], g[7], g[8]), DVec3::new(g[9], g[10], g[11]))
}

fn predict(g: &Axes, theta: f64, phi: f64, q: DVec3) -> DVec3 {
    let (u1, a1, u2, a2) = unpack(g);
    let r1 = DQuat::from_axis_angle(u1.normalize(), theta);
    let r2 = DQuat::from_axis_angle(u2.normalize(), phi);
    a1 + r1 * (a2 + r2 * (q - a2) - a1)
}

/// Fit the two hinges to `frames` (each the child markers' positions, in the same marker order),
/// starting from a proximal axis through `point` along `direction`. `None` with fewer than
/// `min_frames` moving frames, fewer than 3 markers, or a fit that does not converge to finite
/// numbers.
pub fn fit_hinge_pair(frames: &[Vec<DVec3>], point: DVec3, direction: DVec3, min_frames: usize) -> Option<HingePairFit> {
    let markers = frames.first()?.len();
    if markers < 3 || frames.iter().any(|f| f.len() != markers) || direction.length() < 1e-9 {
        return None;
    }
    let mut kept: Vec<&Vec<DVec3>> = vec![&frames[0]];
    for frame in &frames[1..] {
        let last = kept[kept.len() - 1];
        if frame.iter().zip(last).any(|(p, q)| (*p - *q).length() > MIN_MOTION_MM) {
            kept.push(frame);
        }
    }
    if kept.len() > MAX_FRAMES {
        let step = kept.len() as f64 / MAX_FRAMES as f64;
        kept = (0..MAX_FRAMES).map(|i| kept[(i as f64 * step) as usize]).collect();
    }
    if kept.len() < min_frames.max(12) {
        return None;
    }
    let reference = kept[0].clone();
    let u1 = direction.normalize();
    // The distal axis starts along the body (first marker to last, square to the proximal axis)
    // through the same point; the fit moves it where the motion puts it.
    let along = reference[markers - 1] - reference[0];
    let u2 = (along - u1 * along.dot(u1)).try_normalize().unwrap_or_else(|| u1.any_orthonormal_vector());
    let mut g: Axes = [u1.x, u1.y, u1.z, point.x, point.y, point.z, u2.x, u2.y, u2.z, point.x, point.y, point.z];
    let mut angles = vec![[0.0f64; 2]; kept.len()];
    let mut damping = 1e-3;
    let residual = |g: &Axes, angles: &[[f64; 2]]| -> f64 {
        let mut sq = 0.0;
        for (frame, [theta, phi]) in kept.iter().zip(angles) {
            for (q, y) in reference.iter().zip(frame.iter()) {
                sq += (predict(g, *theta, *phi, *q) - *y).length_squared();
            }
        }
        sq
    };
    const STEP: f64 = 1e-6;
    for _ in 0..ROUNDS {
        // Each frame's angles, the axes fixed.
        for (frame, angle) in kept.iter().zip(angles.iter_mut()) {
            for _ in 0..3 {
                let (mut jtj, mut jtr) = (SMatrix::<f64, 2, 2>::zeros(), SVector::<f64, 2>::zeros());
                for (q, y) in reference.iter().zip(frame.iter()) {
                    let r = predict(&g, angle[0], angle[1], *q) - *y;
                    let d_theta = (predict(&g, angle[0] + STEP, angle[1], *q) - *y - r) / STEP;
                    let d_phi = (predict(&g, angle[0], angle[1] + STEP, *q) - *y - r) / STEP;
                    let columns = [d_theta, d_phi];
                    for i in 0..2 {
                        jtr[i] += columns[i].dot(r);
                        for k in 0..2 {
                            jtj[(i, k)] += columns[i].dot(columns[k]);
                        }
                    }
                }
                jtj[(0, 0)] += 1e-9;
                jtj[(1, 1)] += 1e-9;
                let Some(delta) = jtj.lu().solve(&jtr) else { break };
                angle[0] -= delta[0];
                angle[1] -= delta[1];
            }
        }
        // The axes, the angles fixed: damped Gauss-Newton with a forward-difference Jacobian.
        let (mut jtj, mut jtr) = (SMatrix::<f64, 12, 12>::zeros(), SVector::<f64, 12>::zeros());
        for (frame, [theta, phi]) in kept.iter().zip(&angles) {
            for (q, y) in reference.iter().zip(frame.iter()) {
                let r = predict(&g, *theta, *phi, *q) - *y;
                let mut columns = [DVec3::ZERO; 12];
                for (k, column) in columns.iter_mut().enumerate() {
                    let mut moved = g;
                    moved[k] += STEP;
                    *column = (predict(&moved, *theta, *phi, *q) - *y - r) / STEP;
                }
                for i in 0..12 {
                    jtr[i] += columns[i].dot(r);
                    for k in i..12 {
                        jtj[(i, k)] += columns[i].dot(columns[k]);
                    }
                }
            }
        }
        for i in 0..12 {
            for k in 0..i {
                jtj[(i, k)] = jtj[(k, i)];
            }
        }
        // Levenberg-Marquardt: a step is kept only if it lowers the cost. Each axis point is
        // held where the line is nearest the start (it may slide along its line at no cost).
        let before = residual(&g, &angles);
        let mut improved = false;
        for _ in 0..8 {
            let mut damped = jtj;
            for i in 0..12 {
                damped[(i, i)] += damping * (jtj[(i, i)] + 1e-9);
            }
            let Some(delta) = damped.lu().solve(&jtr) else { break };
            let mut trial = g;
            for k in 0..12 {
                trial[k] -= delta[k];
            }
            for (axis, at) in [(0, 3), (6, 9)] {
                let u = DVec3::new(trial[axis], trial[axis + 1], trial[axis + 2]).try_normalize()?;
                let a = DVec3::new(trial[at], trial[at + 1], trial[at + 2]);
                let a = a - u * u.dot(a - point);
                trial[axis..axis + 3].copy_from_slice(&u.to_array());
                trial[at..at + 3].copy_from_slice(&a.to_array());
            }
            if residual(&trial, &angles) < before {
                g = trial;
                damping = (damping / 3.0).max(1e-9);
                improved = true;
                break;
            }
            damping *= 10.0;
        }
        if !improved {
            break;
        }
    }
    let sq = residual(&g, &angles);
    let (u1, a1, _, _) = unpack(&g);
    let residual_rms_mm = (sq / (kept.len() * markers) as f64).sqrt();
    (residual_rms_mm.is_finite() && a1.is_finite() && u1.is_finite()).then_some(HingePairFit {
        point: a1,
        direction: u1.normalize(),
        residual_rms_mm,
        frames: kept.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A foot turning about an ankle axis and, below and behind it, a subtalar axis, as the
    /// skeleton-driven gym moves it: the pair recovers the ankle axis where a single centre of
    /// rotation falls between the two.
    #[test]
    fn the_ankle_axis_is_recovered_under_a_turning_subtalar() {
        let ankle = DVec3::new(-5.0, 3.0, -430.0);
        let ankle_axis = DVec3::new(0.99, 0.05, -0.08).normalize();
        let subtalar = ankle + DVec3::new(0.0, -8.75, -26.25);
        let subtalar_axis = DVec3::new(0.1, 0.95, 0.3).normalize();
        let markers =
            [DVec3::new(0.0, -60.0, -30.0), DVec3::new(-45.0, 100.0, -45.0), DVec3::new(5.0, 150.0, -30.0), DVec3::new(20.0, 40.0, -10.0)];
        let mut state = 7u64;
        let mut noise = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 0.6
        };
        let mut frames = Vec::new();
        for f in 0..1200 {
            let t = f as f64 / 120.0;
            // The ankle through plantar- and dorsiflexion, the subtalar through inversion and
            // eversion at another pace; still stretches between.
            let theta = if f % 400 < 300 { (t * 2.1).sin() * 0.6 - 0.2 } else { 0.0 };
            let phi = if f % 300 < 200 { (t * 1.3).sin() * 0.35 } else { 0.0 };
            let r1 = DQuat::from_axis_angle(ankle_axis, theta);
            let r2 = DQuat::from_axis_angle(subtalar_axis, phi);
            frames.push(
                markers
                    .iter()
                    .map(|m| {
                        let q = ankle + *m;
                        ankle + r1 * (subtalar + r2 * (q - subtalar) - ankle) + DVec3::new(noise(), noise(), noise())
                    })
                    .collect::<Vec<_>>(),
            );
        }
        let start = ankle + DVec3::new(0.0, 6.0, 8.0);
        let fit = fit_hinge_pair(&frames, start, DVec3::X, 30).expect("fits");
        let off_axis = |p: DVec3| {
            let d = p - ankle;
            (d - ankle_axis * d.dot(ankle_axis)).length()
        };
        // Measured: the fitted axis passes 0.0x mm from the ankle, within 0.1° of its direction.
        let angle = fit.direction.dot(ankle_axis).abs().clamp(-1.0, 1.0).acos().to_degrees();
        assert!(off_axis(fit.point) < 0.5, "axis passes {:.2} mm from the ankle", off_axis(fit.point));
        assert!(angle < 0.5, "axis {angle:.2}° off");
        assert!(fit.residual_rms_mm < 0.5, "residual {:.3} mm", fit.residual_rms_mm);
        // Too few moving frames: no fit.
        assert!(fit_hinge_pair(&frames[..5], start, DVec3::X, 30).is_none());
    }
}
