//! Liquid clusters: connected sets of liquid-containing (full or partial) main pores.
//!
//! Each cluster keeps its reached pores (liquid pores with at least one throat to a gas pore)
//! ordered by representative entry radius, so its draining pore is read off in O(log n):
//! largest representative r_ce first, ties broken by the lowest pore id.
//!
//! When a pore empties only its own cluster can change. The relabel runs one breadth-first search
//! per liquid neighbour of the emptied pore, interleaved one pore at a time; searches that meet
//! merge, and the relabel stops as soon as at most one group is still growing. The finished groups
//! are complete components and get new labels; the unfinished one keeps the old label without
//! being walked to the end. The cost is therefore proportional to (number of neighbours) x (size of
//! the smaller parts), not to the size of the cluster.

use super::ids::dense_id;
use super::network::Adjacency;
use std::cmp::Reverse;
use std::collections::{BTreeSet, VecDeque};

dense_id!(
    /// Label of a live cluster; also its index into per-cluster arrays (below
    /// [`Clusters::capacity`]). Labels are reused after a cluster disappears.
    ClusterId
);

/// Order key of a reached pore: largest radius first, then lowest id. Radii are positive and
/// finite, so their IEEE bit patterns order like the values.
type ReachKey = (Reverse<u64>, u32);

fn key(radius: f64, pore: u32) -> ReachKey {
    (Reverse(radius.to_bits()), pore)
}

#[derive(Clone, Debug, Default)]
struct Cluster {
    reached: BTreeSet<ReachKey>,
    /// Liquid volume, m3, kept up to date incrementally.
    volume: f64,
    /// Number of pores.
    size: usize,
}

/// All clusters of a drying network.
#[derive(Clone, Debug)]
pub(crate) struct Clusters {
    /// Cluster of each pore; `None` for gas (an empty main pore or a boundary-layer pore).
    label: Vec<Option<ClusterId>>,
    slots: Vec<Option<Cluster>>,
    free: Vec<ClusterId>,
    alive: usize,
    // Scratch of the interleaved search: a pore is visited by the current search when
    // `stamp[p] == epoch`; `owner[p]` says which of the seeds reached it first.
    stamp: Vec<u32>,
    owner: Vec<u32>,
    epoch: u32,
}

impl Clusters {
    /// Labels the liquid pores from scratch. `rep[p] > 0` marks a reached pore with that
    /// representative entry radius.
    pub(crate) fn build(adj: &Adjacency, liquid: &[bool], rep: &[f64], volume: &[f64]) -> Self {
        let n = liquid.len();
        let mut this = Self {
            label: vec![None; n],
            slots: Vec::new(),
            free: Vec::new(),
            alive: 0,
            stamp: vec![0; n],
            owner: vec![0; n],
            epoch: 0,
        };
        let mut stack = Vec::new();
        for start in 0..n {
            if !liquid[start] || this.label[start].is_some() {
                continue;
            }
            let c = this.new_cluster();
            let mut cl = Cluster::default();
            this.label[start] = Some(c);
            stack.push(start);
            while let Some(p) = stack.pop() {
                cl.size += 1;
                cl.volume += volume[p];
                if rep[p] > 0.0 {
                    cl.reached.insert(key(rep[p], p as u32));
                }
                for &(_, q) in adj.neighbours(p) {
                    let q = q as usize;
                    if liquid[q] && this.label[q].is_none() {
                        this.label[q] = Some(c);
                        stack.push(q);
                    }
                }
            }
            this.slots[c.index()] = Some(cl);
        }
        this
    }

    /// Clusters with the given `labels` (which must label connected sets of liquid pores:
    /// the labels of an earlier state of the same network topology and fill states). `rep`
    /// and `volume` as in [`Clusters::build`]. Unused labels below the largest become free.
    pub(crate) fn from_labels(label: Vec<Option<ClusterId>>, rep: &[f64], volume: &[f64]) -> Self {
        let n = label.len();
        let capacity = label
            .iter()
            .flatten()
            .map(|c| c.index() + 1)
            .max()
            .unwrap_or(0);
        let mut slots: Vec<Option<Cluster>> = vec![None; capacity];
        for (p, c) in label.iter().enumerate() {
            let Some(c) = c else {
                continue;
            };
            let cl = slots[c.index()].get_or_insert_with(Cluster::default);
            cl.size += 1;
            cl.volume += volume[p];
            if rep[p] > 0.0 {
                cl.reached.insert(key(rep[p], p as u32));
            }
        }
        // Free labels are reused lowest last (as `new_cluster` pops them).
        let free: Vec<ClusterId> = (0..capacity)
            .rev()
            .filter(|&c| slots[c].is_none())
            .map(ClusterId::new)
            .collect();
        let alive = capacity - free.len();
        Self {
            label,
            slots,
            free,
            alive,
            stamp: vec![0; n],
            owner: vec![0; n],
            epoch: 0,
        }
    }

    /// The running books a rebuild from labels would not reproduce bit for bit: the volume of
    /// every slot (`None` when free) and the free labels in reuse order.
    pub(crate) fn books(&self) -> (Vec<Option<f64>>, &[ClusterId]) {
        let volumes = self
            .slots
            .iter()
            .map(|s| s.as_ref().map(|c| c.volume))
            .collect();
        (volumes, &self.free)
    }

    fn new_cluster(&mut self) -> ClusterId {
        self.alive += 1;
        if let Some(c) = self.free.pop() {
            self.slots[c.index()] = Some(Cluster::default());
            c
        } else {
            self.slots.push(Some(Cluster::default()));
            ClusterId::new(self.slots.len() - 1)
        }
    }

    fn get(&self, c: ClusterId) -> &Cluster {
        self.slots[c.index()]
            .as_ref()
            .expect("cluster label refers to a live cluster")
    }

    fn get_mut(&mut self, c: ClusterId) -> &mut Cluster {
        self.slots[c.index()]
            .as_mut()
            .expect("cluster label refers to a live cluster")
    }

    /// Cluster of pore `p`; `None` for gas.
    #[inline]
    pub(crate) fn label(&self, p: usize) -> Option<ClusterId> {
        self.label[p]
    }

    /// All labels, per pore.
    pub(crate) fn labels(&self) -> &[Option<ClusterId>] {
        &self.label
    }

    /// Number of live clusters.
    pub(crate) fn count(&self) -> usize {
        self.alive
    }

    /// True when `c` labels a live cluster.
    pub(crate) fn is_live(&self, c: ClusterId) -> bool {
        self.slots.get(c.index()).is_some_and(Option::is_some)
    }

    /// Upper bound of cluster ids (for per-cluster arrays).
    pub(crate) fn capacity(&self) -> usize {
        self.slots.len()
    }

    /// Live cluster ids in increasing order.
    pub(crate) fn ids(&self) -> impl Iterator<Item = ClusterId> + '_ {
        self.slots
            .iter()
            .enumerate()
            .filter(|(_, s)| s.is_some())
            .map(|(c, _)| ClusterId::new(c))
    }

    /// Draining pore of cluster `c` and its representative radius.
    pub(crate) fn draining(&self, c: ClusterId) -> Option<(u32, f64)> {
        self.get(c)
            .reached
            .first()
            .map(|&(Reverse(bits), p)| (p, f64::from_bits(bits)))
    }

    /// The reached pores of cluster `c` in draining order (the draining pore first).
    pub(crate) fn reached_in_order(&self, c: ClusterId) -> impl Iterator<Item = u32> + '_ {
        self.get(c).reached.iter().map(|&(_, p)| p)
    }

    /// Liquid volume of cluster `c`, m3.
    pub(crate) fn volume(&self, c: ClusterId) -> f64 {
        self.get(c).volume
    }

    /// Number of pores of cluster `c`.
    pub(crate) fn size(&self, c: ClusterId) -> usize {
        self.get(c).size
    }

    /// Records that `dv` m3 of liquid left cluster `c`.
    pub(crate) fn remove_volume(&mut self, c: ClusterId, dv: f64) {
        self.get_mut(c).volume -= dv;
    }

    /// Liquid pore `p` got representative radius `new` (was `old`, 0 = not reached).
    pub(crate) fn update_reach(&mut self, p: u32, old: f64, new: f64) {
        let c = self.label[p as usize].expect("only a liquid pore is reached");
        let cl = self.get_mut(c);
        if old > 0.0 {
            cl.reached.remove(&key(old, p));
        }
        cl.reached.insert(key(new, p));
    }

    /// Liquid pore `k` (radius `rep_k`, already drained to zero liquid) leaves its cluster; the
    /// cluster is split into its connected parts. Returns the newly created clusters with their
    /// pores (the parts that left the old label; their size is bounded by the smaller parts).
    pub(crate) fn remove_pore(
        &mut self,
        k: usize,
        rep_k: f64,
        adj: &Adjacency,
        rep: &[f64],
        volume: &[f64],
    ) -> Vec<(ClusterId, Vec<usize>)> {
        let c = self.label[k].expect("only a liquid pore empties");
        self.label[k] = None;
        {
            let cl = self.get_mut(c);
            cl.reached.remove(&key(rep_k, k as u32));
            cl.size -= 1;
        }
        // Distinct liquid neighbours, in adjacency order (deterministic).
        let mut seeds: Vec<usize> = Vec::new();
        for &(_, q) in adj.neighbours(k) {
            let q = q as usize;
            if self.label[q] == Some(c) && !seeds.contains(&q) {
                seeds.push(q);
            }
        }
        if seeds.is_empty() {
            // The cluster was this pore alone.
            self.slots[c.index()] = None;
            self.free.push(c);
            self.alive -= 1;
            return Vec::new();
        }
        if seeds.len() == 1 {
            return Vec::new();
        }
        self.split(c, &seeds, adj, rep, volume)
    }

    // The searches index several parallel per-seed arrays while borrowing `self`.
    #[allow(clippy::needless_range_loop)]
    fn split(
        &mut self,
        c: ClusterId,
        seeds: &[usize],
        adj: &Adjacency,
        rep: &[f64],
        volume: &[f64],
    ) -> Vec<(ClusterId, Vec<usize>)> {
        let d = seeds.len();
        self.epoch = self.epoch.wrapping_add(1);
        if self.epoch == 0 {
            self.stamp.fill(0);
            self.epoch = 1;
        }
        let epoch = self.epoch;
        let mut queues: Vec<VecDeque<usize>> = vec![VecDeque::new(); d];
        let mut visited: Vec<Vec<usize>> = vec![Vec::new(); d];
        let mut parent: Vec<usize> = (0..d).collect();
        fn root(parent: &mut [usize], mut i: usize) -> usize {
            while parent[i] != i {
                parent[i] = parent[parent[i]];
                i = parent[i];
            }
            i
        }
        for (i, &s) in seeds.iter().enumerate() {
            self.stamp[s] = epoch;
            self.owner[s] = i as u32;
            queues[i].push_back(s);
            visited[i].push(s);
        }
        loop {
            // Groups still growing, and number of groups.
            let mut groups = 0;
            let mut growing = 0;
            let mut group_growing = vec![false; d];
            for i in 0..d {
                let r = root(&mut parent, i);
                if r == i {
                    groups += 1;
                }
                if !queues[i].is_empty() {
                    group_growing[r] = true;
                }
            }
            for (i, &g) in group_growing.iter().enumerate() {
                if g && root(&mut parent, i) == i {
                    growing += 1;
                }
            }
            if groups == 1 || growing <= 1 {
                break;
            }
            for i in 0..d {
                let Some(p) = queues[i].pop_front() else {
                    continue;
                };
                for &(_, q) in adj.neighbours(p) {
                    let q = q as usize;
                    if self.label[q] != Some(c) {
                        continue;
                    }
                    if self.stamp[q] != epoch {
                        self.stamp[q] = epoch;
                        self.owner[q] = i as u32;
                        queues[i].push_back(q);
                        visited[i].push(q);
                    } else {
                        let a = root(&mut parent, i);
                        let b = root(&mut parent, self.owner[q] as usize);
                        if a != b {
                            // Keep the lower index as root: deterministic.
                            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
                            parent[hi] = lo;
                        }
                    }
                }
            }
        }
        // Collect groups (roots in increasing order) with their size and growth state.
        let mut roots: Vec<usize> = Vec::new();
        let mut members: Vec<Vec<usize>> = vec![Vec::new(); d];
        for i in 0..d {
            let r = root(&mut parent, i);
            if !roots.contains(&r) {
                roots.push(r);
            }
            members[r].push(i);
        }
        if roots.len() == 1 {
            return Vec::new();
        }
        let growing_root = roots
            .iter()
            .copied()
            .find(|&r| members[r].iter().any(|&i| !queues[i].is_empty()));
        let keep = growing_root.unwrap_or_else(|| {
            // All parts complete: the largest keeps the label (ties: the first root).
            let mut best = roots[0];
            let mut best_size = 0;
            for &r in &roots {
                let s: usize = members[r].iter().map(|&i| visited[i].len()).sum();
                if s > best_size {
                    best = r;
                    best_size = s;
                }
            }
            best
        });
        let mut created = Vec::new();
        for &r in &roots {
            if r == keep {
                continue;
            }
            let nc = self.new_cluster();
            let mut cl = Cluster::default();
            let mut moved_keys = Vec::new();
            let mut moved = Vec::new();
            for &i in &members[r] {
                moved.extend_from_slice(&visited[i]);
                for &p in &visited[i] {
                    self.label[p] = Some(nc);
                    cl.size += 1;
                    cl.volume += volume[p];
                    if rep[p] > 0.0 {
                        let k = key(rep[p], p as u32);
                        moved_keys.push(k);
                        cl.reached.insert(k);
                    }
                }
            }
            let old = self.get_mut(c);
            old.size -= cl.size;
            old.volume -= cl.volume;
            for k in &moved_keys {
                old.reached.remove(k);
            }
            self.slots[nc.index()] = Some(cl);
            created.push((nc, moved));
        }
        created
    }
}
