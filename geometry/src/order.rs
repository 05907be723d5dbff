//! Insertion order: biased randomized insertion order (BRIO, Amenta, Choi & Rote 2003) with each
//! round sorted along a 3D Hilbert curve, so consecutive points are close (short walks) while
//! the rounds keep the randomness that bounds the expected work.

/// Smallest round of the BRIO; smaller inputs are one Hilbert-sorted round.
const FIRST_ROUND: usize = 1000;
/// Bits per axis of the Hilbert key (3 x 21 = 63 bits).
const HILBERT_BITS: u32 = 21;
/// Fraction of points left out on each side when fitting the quantisation box, so a few far
/// points (the wall spheres) do not squash all others into one Hilbert cell.
const BOX_QUANTILE: f64 = 0.001;
/// Fewest points left out on each side of the quantisation box.
const MIN_LEFT_OUT: usize = 6;
/// A point farther than this many box extents outside the quantile box is inserted first.
const FAR_FACTOR: f64 = 10.0;

/// The deterministic generator of the insertion order: it depends only on the input.
pub(crate) use crate::random::SplitMix64 as SplitMix;

/// Position of a quantised point along the Hilbert curve (Skilling 2004, axes to transpose).
fn hilbert_key(mut x: [u32; 3]) -> u64 {
    let m = 1u32 << (HILBERT_BITS - 1);
    let mut q = m;
    while q > 1 {
        let p = q - 1;
        for i in 0..3 {
            if x[i] & q != 0 {
                x[0] ^= p;
            } else {
                let t = (x[0] ^ x[i]) & p;
                x[0] ^= t;
                x[i] ^= t;
            }
        }
        q >>= 1;
    }
    x[1] ^= x[0];
    x[2] ^= x[1];
    let mut t = 0;
    let mut q = m;
    while q > 1 {
        if x[2] & q != 0 {
            t ^= q - 1;
        }
        q >>= 1;
    }
    for v in &mut x {
        *v ^= t;
    }
    let mut key = 0u64;
    for b in (0..HILBERT_BITS).rev() {
        for v in &x {
            key = (key << 1) | u64::from((v >> b) & 1);
        }
    }
    key
}

/// Lower and upper quantiles of one coordinate.
fn robust_range(values: &mut [f64]) -> (f64, f64) {
    let n = values.len();
    // At least 6 points (the walls) are left out of the box when there are enough points.
    let k = (((n as f64) * BOX_QUANTILE) as usize)
        .max(MIN_LEFT_OUT)
        .min((n - 1) / 4);
    let lo = *values.select_nth_unstable_by(k, f64::total_cmp).1;
    let hi = *values.select_nth_unstable_by(n - 1 - k, f64::total_cmp).1;
    (lo, hi)
}

/// The insertion order of `positions` (a permutation of their indices).
pub(crate) fn insertion_order(positions: &[[f64; 3]]) -> Vec<u32> {
    let n = positions.len();
    if n == 0 {
        return Vec::new();
    }
    let mut lo = [0.0; 3];
    let mut scale = [0.0; 3];
    let mut buf: Vec<f64> = Vec::with_capacity(n);
    for axis in 0..3 {
        buf.clear();
        buf.extend(positions.iter().map(|p| p[axis]));
        let (l, h) = robust_range(&mut buf);
        lo[axis] = l;
        let extent = h - l;
        scale[axis] = if extent > 0.0 {
            f64::from((1u32 << HILBERT_BITS) - 1) / extent
        } else {
            0.0
        };
    }
    let max_q = f64::from((1u32 << HILBERT_BITS) - 1);
    let key = |p: &[f64; 3]| {
        let mut q = [0u32; 3];
        for axis in 0..3 {
            let t = ((p[axis] - lo[axis]) * scale[axis]).clamp(0.0, max_q);
            q[axis] = t as u32;
        }
        hilbert_key(q)
    };

    // Far points (the wall spheres: far outside the box of the others) come first, in input
    // order: they are hull vertices, and inserting them into a triangulation of small cells
    // would make every power test with them as the query nearly degenerate (filter failures).
    let far = |p: &[f64; 3]| {
        (0..3).any(|axis| {
            if scale[axis] == 0.0 {
                // A flat box says nothing about what is far on this axis.
                return false;
            }
            let extent = max_q / scale[axis];
            p[axis] < lo[axis] - FAR_FACTOR * extent
                || p[axis] > lo[axis] + (1.0 + FAR_FACTOR) * extent
        })
    };
    let (mut first, mut order): (Vec<u32>, Vec<u32>) =
        (0..n as u32).partition(|&i| far(&positions[i as usize]));
    let mut rng = SplitMix::new(0x005E_ED0F_D3A7);
    for i in (1..order.len()).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        order.swap(i, j);
    }
    let n = order.len();
    // Rounds from the end: the last half, the quarter before it, ... down to FIRST_ROUND.
    let mut bounds = vec![n];
    let mut end = n;
    while end > FIRST_ROUND {
        end /= 2;
        bounds.push(end);
    }
    bounds.push(0);
    bounds.reverse();
    let mut keyed: Vec<(u64, u32)> = Vec::new();
    for w in bounds.windows(2) {
        let (s, e) = (w[0], w[1]);
        keyed.clear();
        keyed.extend(
            order[s..e]
                .iter()
                .map(|&i| (key(&positions[i as usize]), i)),
        );
        keyed.sort_unstable();
        for (slot, &(_, i)) in order[s..e].iter_mut().zip(keyed.iter()) {
            *slot = i;
        }
    }
    first.extend_from_slice(&order);
    first
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hilbert_keys_are_a_bijection_on_a_small_grid() {
        // On the 2^21 grid restricted to its first 4 x 4 x 4 corner cube the keys are distinct.
        let mut keys = Vec::new();
        for x in 0..4 {
            for y in 0..4 {
                for z in 0..4 {
                    keys.push(hilbert_key([x, y, z]));
                }
            }
        }
        keys.sort_unstable();
        keys.dedup();
        assert_eq!(keys.len(), 64);
    }

    #[test]
    fn far_points_come_first() {
        let mut pts: Vec<[f64; 3]> = (0..100)
            .map(|i| {
                let f = f64::from(i);
                [f.sin(), (f * 0.7).cos(), (f * 0.3).sin()]
            })
            .collect();
        for k in 0..3 {
            for s in [-1.0, 1.0] {
                let mut p = [0.0; 3];
                p[k] = s * 1e5;
                pts.push(p);
            }
        }
        let o = insertion_order(&pts);
        assert_eq!(&o[..6], &[100, 101, 102, 103, 104, 105]);
    }

    #[test]
    fn order_is_a_permutation() {
        let pts: Vec<[f64; 3]> = (0..3000)
            .map(|i| {
                let f = f64::from(i);
                [f.sin(), (f * 0.7).cos(), (f * 0.3).sin()]
            })
            .collect();
        let mut o = insertion_order(&pts);
        o.sort_unstable();
        assert!(o.iter().enumerate().all(|(i, &v)| v as usize == i));
    }
}
