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

use super::network::Adjacency;
use std::cmp::Reverse;
use std::collections::{BTreeSet, VecDeque};

/// Label of a pore that holds no liquid (gas: empty main pore or boundary-layer pore).
pub(crate) const NO_CLUSTER: u32 = u32::MAX;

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
    label: Vec<u32>,
    slots: Vec<Option<Cluster>>,
    free: Vec<u32>,
    alive: usize,
    // Scratch of the interleaved search: a pore is visited by the current search when
    // `stamp[p] == epoch`; `owner[p]` says which of the seeds reached it first.
    stamp: Vec<u32>,
    owner: Vec<u8>,
    epoch: u32,
}

impl Clusters {
    /// Labels the liquid pores from scratch. `rep[p] > 0` marks a reached pore with that
    /// representative entry radius.
    pub(crate) fn build(adj: &Adjacency, liquid: &[bool], rep: &[f64], volume: &[f64]) -> Self {
        let n = liquid.len();
        let mut this = Self {
            label: vec![NO_CLUSTER; n],
            slots: Vec::new(),
            free: Vec::new(),
            alive: 0,
            stamp: vec![0; n],
            owner: vec![0; n],
            epoch: 0,
        };
        let mut stack = Vec::new();
        for start in 0..n {
            if !liquid[start] || this.label[start] != NO_CLUSTER {
                continue;
            }
            let c = this.new_cluster();
            let mut cl = Cluster::default();
            this.label[start] = c;
            stack.push(start);
            while let Some(p) = stack.pop() {
                cl.size += 1;
                cl.volume += volume[p];
                if rep[p] > 0.0 {
                    cl.reached.insert(key(rep[p], p as u32));
                }
                for &(_, q) in adj.neighbours(p) {
                    let q = q as usize;
                    if liquid[q] && this.label[q] == NO_CLUSTER {
                        this.label[q] = c;
                        stack.push(q);
                    }
                }
            }
            this.slots[c as usize] = Some(cl);
        }
        this
    }

    fn new_cluster(&mut self) -> u32 {
        self.alive += 1;
        if let Some(c) = self.free.pop() {
            self.slots[c as usize] = Some(Cluster::default());
            c
        } else {
            self.slots.push(Some(Cluster::default()));
            (self.slots.len() - 1) as u32
        }
    }

    fn get(&self, c: u32) -> &Cluster {
        self.slots[c as usize]
            .as_ref()
            .expect("cluster label refers to a live cluster")
    }

    fn get_mut(&mut self, c: u32) -> &mut Cluster {
        self.slots[c as usize]
            .as_mut()
            .expect("cluster label refers to a live cluster")
    }

    /// Cluster of pore `p`, or [`NO_CLUSTER`].
    #[inline]
    pub(crate) fn label(&self, p: usize) -> u32 {
        self.label[p]
    }

    /// All labels, per pore.
    pub(crate) fn labels(&self) -> &[u32] {
        &self.label
    }

    /// Number of live clusters.
    pub(crate) fn count(&self) -> usize {
        self.alive
    }

    /// Upper bound of cluster ids (for per-cluster arrays).
    pub(crate) fn capacity(&self) -> usize {
        self.slots.len()
    }

    /// Live cluster ids in increasing order.
    pub(crate) fn ids(&self) -> impl Iterator<Item = u32> + '_ {
        self.slots
            .iter()
            .enumerate()
            .filter(|(_, s)| s.is_some())
            .map(|(c, _)| c as u32)
    }

    /// Draining pore of cluster `c` and its representative radius.
    pub(crate) fn draining(&self, c: u32) -> Option<(u32, f64)> {
        self.get(c)
            .reached
            .first()
            .map(|&(Reverse(bits), p)| (p, f64::from_bits(bits)))
    }

    /// The reached pores of cluster `c` in draining order (the draining pore first).
    pub(crate) fn reached_in_order(&self, c: u32) -> impl Iterator<Item = u32> + '_ {
        self.get(c).reached.iter().map(|&(_, p)| p)
    }

    /// Liquid volume of cluster `c`, m3.
    pub(crate) fn volume(&self, c: u32) -> f64 {
        self.get(c).volume
    }

    /// Number of pores of cluster `c`.
    pub(crate) fn size(&self, c: u32) -> usize {
        self.get(c).size
    }

    /// Records that `dv` m3 of liquid left cluster `c`.
    pub(crate) fn remove_volume(&mut self, c: u32, dv: f64) {
        self.get_mut(c).volume -= dv;
    }

    /// Pore `p` of cluster `c` got representative radius `new` (was `old`, 0 = not reached).
    pub(crate) fn update_reach(&mut self, p: u32, old: f64, new: f64) {
        let c = self.label[p as usize];
        let cl = self.get_mut(c);
        if old > 0.0 {
            cl.reached.remove(&key(old, p));
        }
        cl.reached.insert(key(new, p));
    }

    /// Pore `k` (radius `rep_k`, already drained to zero liquid) leaves its cluster; the cluster
    /// is split into its connected parts. Returns the newly created clusters with their pores
    /// (the parts that left the old label; their size is bounded by the smaller parts).
    pub(crate) fn remove_pore(
        &mut self,
        k: usize,
        rep_k: f64,
        adj: &Adjacency,
        rep: &[f64],
        volume: &[f64],
    ) -> Vec<(u32, Vec<usize>)> {
        let c = self.label[k];
        self.label[k] = NO_CLUSTER;
        {
            let cl = self.get_mut(c);
            cl.reached.remove(&key(rep_k, k as u32));
            cl.size -= 1;
        }
        // Distinct liquid neighbours, in adjacency order (deterministic).
        let mut seeds: Vec<usize> = Vec::new();
        for &(_, q) in adj.neighbours(k) {
            let q = q as usize;
            if self.label[q] == c && !seeds.contains(&q) {
                seeds.push(q);
            }
        }
        if seeds.is_empty() {
            // The cluster was this pore alone.
            self.slots[c as usize] = None;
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
        c: u32,
        seeds: &[usize],
        adj: &Adjacency,
        rep: &[f64],
        volume: &[f64],
    ) -> Vec<(u32, Vec<usize>)> {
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
            self.owner[s] = i as u8;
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
                    if self.label[q] != c {
                        continue;
                    }
                    if self.stamp[q] != epoch {
                        self.stamp[q] = epoch;
                        self.owner[q] = i as u8;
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
                    self.label[p] = nc;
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
            self.slots[nc as usize] = Some(cl);
            created.push((nc, moved));
        }
        created
    }
}
