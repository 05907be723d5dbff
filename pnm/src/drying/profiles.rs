//! Saturation profiles over horizontal slices of main pores, built bottom-up as in thesis 3.4:
//! slice k (1..n) takes the main pores not yet assigned whose power-centre height above the
//! aggregate bottom is below k H / n; the top slice also takes any pore left above H. A slice's
//! height is the mean z of its pores and its saturation is its liquid volume over its void
//! volume. Slices that receive no pore are dropped.

use super::network::{DryingNetwork, Region};

/// The slices of a network, built bottom-up as in thesis 3.4: slice k (1..n) takes the main
/// pores not yet assigned whose power-centre height above the aggregate bottom is below
/// k H / n; the top slice also takes any pore left above H. A slice's height is the mean z of
/// its pores and its saturation is its liquid volume over its void volume. Slices that receive
/// no pore are dropped.
#[derive(Clone, Debug, PartialEq)]
pub struct Slices {
    /// Main pore ids of each slice, bottom first.
    pub pores: Vec<Vec<u32>>,
    /// Mean power-centre height of each slice's pores, m.
    pub height: Vec<f64>,
    /// Void volume of each slice, m3.
    pub volume: Vec<f64>,
    /// Aggregate bottom used (lowest main power centre; boundary cells' centres lie on the
    /// bottom wall), m.
    pub bottom: f64,
}

impl Slices {
    /// Builds `n` bottom-up slices over the aggregate height `net.height`.
    pub fn bottom_up(net: &DryingNetwork, n: usize) -> Self {
        let n = n.max(1);
        let main: Vec<usize> = (0..net.pores.len())
            .filter(|&p| net.pores[p].region == Region::Main)
            .collect();
        let bottom = main
            .iter()
            .map(|&p| net.pores[p].position[2])
            .fold(f64::INFINITY, f64::min);
        let mut assigned = vec![false; net.pores.len()];
        let mut this = Self {
            pores: Vec::new(),
            height: Vec::new(),
            volume: Vec::new(),
            bottom,
        };
        for k in 1..=n {
            let limit = k as f64 * net.height / n as f64;
            let mut slice = Vec::new();
            for &p in &main {
                if !assigned[p] && (k == n || net.pores[p].position[2] - bottom < limit) {
                    assigned[p] = true;
                    slice.push(p as u32);
                }
            }
            if slice.is_empty() {
                continue;
            }
            let mean_z = slice
                .iter()
                .map(|&p| net.pores[p as usize].position[2])
                .sum::<f64>()
                / slice.len() as f64;
            let volume = slice.iter().map(|&p| net.pores[p as usize].volume).sum();
            this.pores.push(slice);
            this.height.push(mean_z);
            this.volume.push(volume);
        }
        this
    }

    /// Saturation of each slice for the per-pore liquid volumes `liquid` (NaN for a slice of
    /// zero void volume).
    pub fn saturation(&self, liquid: &[f64]) -> Vec<f64> {
        self.pores
            .iter()
            .zip(&self.volume)
            .map(|(s, &v)| s.iter().map(|&p| liquid[p as usize]).sum::<f64>() / v)
            .collect()
    }
}

/// A saturation profile taken when the network saturation first fell to a target.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Profile {
    /// Target network saturation (0.9, 0.8, ...).
    pub target: f64,
    /// Actual network saturation of the recorded state (<= target).
    pub saturation: f64,
    /// Time of the recorded state, s.
    pub time: f64,
    /// Saturation of each slice.
    pub slices: Vec<f64>,
}

/// Records profiles at saturation targets as the run passes them.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ProfileRecorder {
    targets: Vec<f64>,
    next: usize,
    /// Profiles recorded so far, in target order.
    pub profiles: Vec<Profile>,
}

impl ProfileRecorder {
    /// Targets in decreasing order, e.g. `[0.9, 0.8, ..., 0.1]`.
    pub fn new(mut targets: Vec<f64>) -> Self {
        targets.sort_by(|a, b| b.total_cmp(a));
        Self {
            targets,
            next: 0,
            profiles: Vec::new(),
        }
    }

    /// The thesis' targets S = 0.9, 0.8, ..., 0.1.
    pub fn deciles() -> Self {
        Self::new((1..=9).rev().map(|k| k as f64 / 10.0).collect())
    }

    /// True when [`ProfileRecorder::observe`] at `saturation` would record a profile.
    pub fn is_due(&self, saturation: f64) -> bool {
        self.next < self.targets.len() && saturation <= self.targets[self.next]
    }

    /// Offers a state; records it for every target it reached for the first time.
    pub fn observe(&mut self, saturation: f64, time: f64, slices: &Slices, liquid: &[f64]) {
        while self.next < self.targets.len() && saturation <= self.targets[self.next] {
            self.profiles.push(Profile {
                target: self.targets[self.next],
                saturation,
                time,
                slices: slices.saturation(liquid),
            });
            self.next += 1;
        }
    }
}
