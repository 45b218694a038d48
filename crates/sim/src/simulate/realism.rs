//! What a real blob detector adds to and takes from the ideal marker projections.
//!
//! In: the ideal (lens-distorted) pixels of the markers a camera sees in one frame. Out: the
//! centroids it reports. Steps: random dropouts (a blob below threshold); merging of markers whose
//! blobs overlap (closer than [`crate::simulate::SimulationConfig::merge_distance_px`]: the
//! detector reports one centroid at their mean); Gaussian pixel noise; random ghost centroids
//! (Poisson count, uniform over the image); persistent reflections (fixed spots per camera that
//! switch on and off as a two-state Markov chain, so they come in stretches of frames).
//! The paper's input (§3, Figure 2(b)) is exactly such 2-D data, with "noise and ghost markers".

use glam::DVec2;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// One camera's fixed reflection spots and whether each is lit in the current frame.
#[derive(Debug, Clone)]
pub struct Reflections {
    spots: Vec<DVec2>,
    lit: Vec<bool>,
    /// Probability per frame that a lit spot goes dark.
    off_probability: f64,
    /// Probability per frame that a dark spot lights up.
    on_probability: f64,
}

impl Reflections {
    /// `count` spots at random places in a `size` image, each lit for stretches of
    /// `mean_on_frames` on average, dark for `mean_off_frames`; started in the chain's steady state.
    pub fn new(rng: &mut ChaCha8Rng, count: usize, size: [u32; 2], mean_on_frames: f64, mean_off_frames: f64) -> Self {
        let spots: Vec<DVec2> = (0..count).map(|_| uniform_pixel(rng, size)).collect();
        let lit_fraction = mean_on_frames / (mean_on_frames + mean_off_frames);
        let lit = (0..count).map(|_| rng.random_bool(lit_fraction.clamp(0.0, 1.0))).collect();
        Self { spots, lit, off_probability: (1.0 / mean_on_frames).min(1.0), on_probability: (1.0 / mean_off_frames).min(1.0) }
    }

    /// Advance one frame.
    pub fn step(&mut self, rng: &mut ChaCha8Rng) {
        for lit in &mut self.lit {
            let flip = if *lit { self.off_probability } else { self.on_probability };
            if rng.random_bool(flip) {
                *lit = !*lit;
            }
        }
    }

    /// The spots lit in the current frame.
    pub fn lit_spots(&self) -> impl Iterator<Item = DVec2> + '_ {
        self.spots.iter().zip(&self.lit).filter(|(_, lit)| **lit).map(|(s, _)| *s)
    }
}

/// A uniformly random pixel of a `size` image (pixel centres at integers, edges at -0.5).
pub fn uniform_pixel(rng: &mut ChaCha8Rng, size: [u32; 2]) -> DVec2 {
    DVec2::new(rng.random_range(-0.5..size[0] as f64 - 0.5), rng.random_range(-0.5..size[1] as f64 - 0.5))
}

/// Group the points of one view whose blobs overlap: points closer than `distance_px` (directly
/// or through a chain of such points) share a group. `group[i]` is set to the smallest index of
/// i's group. O(n²) on the few dozen markers of a view.
pub fn merge_groups(points: &[DVec2], distance_px: f64, group: &mut Vec<usize>) {
    group.clear();
    group.extend(0..points.len());
    let limit2 = distance_px * distance_px;
    for i in 0..points.len() {
        for j in i + 1..points.len() {
            if points[i].distance_squared(points[j]) < limit2 {
                let (a, b) = (root(group, i), root(group, j));
                let (low, high) = (a.min(b), a.max(b));
                group[high] = low;
            }
        }
    }
    for i in 0..points.len() {
        group[i] = root(group, i);
    }
}

fn root(group: &[usize], mut i: usize) -> usize {
    while group[i] != i {
        i = group[i];
    }
    i
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn close_points_merge_transitively_and_far_ones_do_not() {
        let points =
            [DVec2::new(10.0, 10.0), DVec2::new(12.0, 10.0), DVec2::new(500.0, 500.0), DVec2::new(14.5, 10.0), DVec2::new(503.5, 500.0)];
        let mut group = Vec::new();
        merge_groups(&points, 3.0, &mut group);
        assert_eq!(group, vec![0, 0, 2, 0, 4]);
    }

    #[test]
    fn reflections_are_lit_for_the_configured_share_of_frames_in_stretches() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut r = Reflections::new(&mut rng, 4, [2048, 2048], 30.0, 150.0);
        let (mut lit, mut switches, mut before) = (0usize, 0usize, r.lit.clone());
        let frames = 60_000;
        for _ in 0..frames {
            r.step(&mut rng);
            lit += r.lit_spots().count();
            switches += r.lit.iter().zip(&before).filter(|(a, b)| a != b).count();
            before = r.lit.clone();
        }
        let share = lit as f64 / (4 * frames) as f64;
        assert!((share - 30.0 / 180.0).abs() < 0.02, "lit {share}");
        // Mean stretch length = lit frames / number of stretches ~ 30.
        let stretch = lit as f64 / (switches as f64 / 2.0);
        assert!((stretch - 30.0).abs() < 4.0, "stretch {stretch}");
    }
}
