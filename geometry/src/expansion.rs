//! Exact floating-point expansion arithmetic (Shewchuk 1997, "Adaptive precision floating-point
//! arithmetic and fast robust geometric predicates"), written from the paper's definitions.
//!
//! An expansion is a sum of `f64` components, sorted by increasing magnitude and nonoverlapping,
//! whose exact sum is the represented value. Sums and products of expansions are exact (barring
//! overflow and underflow), so the sign of a polynomial in `f64` inputs can be decided exactly.
//! Every expansion here has at least one component (zero is `[0.0]`).

/// 2^27 + 1: splits a 53-bit mantissa into two 26-bit halves (Dekker).
const SPLITTER: f64 = 134_217_729.0;

/// `a + b = x + y` exactly, `x = fl(a + b)`.
#[inline(always)]
pub fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let x = a + b;
    let bv = x - a;
    let av = x - bv;
    (x, (a - av) + (b - bv))
}

/// `a + b = x + y` exactly, valid when `|a| >= |b|` (or `a == 0`).
#[inline(always)]
fn fast_two_sum(a: f64, b: f64) -> (f64, f64) {
    let x = a + b;
    (x, b - (x - a))
}

/// `a - b = x + y` exactly, `x = fl(a - b)`.
#[inline(always)]
pub fn two_diff(a: f64, b: f64) -> (f64, f64) {
    let x = a - b;
    let bv = a - x;
    let av = x + bv;
    (x, (a - av) + (bv - b))
}

#[inline(always)]
fn split(a: f64) -> (f64, f64) {
    let c = SPLITTER * a;
    let big = c - a;
    let hi = c - big;
    (hi, a - hi)
}

/// `a * b = x + y` exactly, `x = fl(a * b)`.
#[inline(always)]
pub fn two_product(a: f64, b: f64) -> (f64, f64) {
    let x = a * b;
    let (ahi, alo) = split(a);
    let (bhi, blo) = split(b);
    let err1 = x - ahi * bhi;
    let err2 = err1 - alo * bhi;
    let err3 = err2 - ahi * blo;
    (x, alo * blo - err3)
}

/// An exact value as a nonoverlapping expansion.
#[derive(Clone, Debug)]
pub struct Expansion(pub Vec<f64>);

impl Expansion {
    /// The expansion of a single `f64`.
    #[cfg(test)]
    pub fn from_f64(a: f64) -> Self {
        Expansion(vec![a])
    }

    /// The exact difference `a - b` (two components at most).
    pub fn diff(a: f64, b: f64) -> Self {
        let (x, y) = two_diff(a, b);
        Self::from_pair(x, y)
    }

    fn from_pair(x: f64, y: f64) -> Self {
        if y == 0.0 {
            Expansion(vec![x])
        } else {
            Expansion(vec![y, x])
        }
    }

    /// Sign of the exact value: -1, 0 or 1.
    pub fn sign(&self) -> i32 {
        // With zero elimination the largest component is last and nonzero unless the value is 0.
        let top = self.0.last().copied().unwrap_or(0.0);
        if top > 0.0 {
            1
        } else if top < 0.0 {
            -1
        } else {
            0
        }
    }

    /// An approximation of the value (the sum of its components).
    #[cfg(test)]
    pub fn estimate(&self) -> f64 {
        self.0.iter().sum()
    }

    /// Exact `self + other` (Shewchuk's fast expansion sum with zero elimination).
    pub fn add(&self, other: &Expansion) -> Expansion {
        let e = &self.0;
        let f = &other.0;
        let mut h = Vec::with_capacity(e.len() + f.len());
        let (mut ei, mut fi) = (0usize, 0usize);
        // Take the smaller-magnitude head first.
        let take_e = |ei: usize, fi: usize| -> bool {
            if ei >= e.len() {
                return false;
            }
            if fi >= f.len() {
                return true;
            }
            let (en, fnow) = (e[ei], f[fi]);
            (fnow > en) == (fnow > -en)
        };
        let mut q;
        if take_e(ei, fi) {
            q = e[ei];
            ei += 1;
        } else {
            q = f[fi];
            fi += 1;
        }
        while ei < e.len() || fi < f.len() {
            let next = if take_e(ei, fi) {
                ei += 1;
                e[ei - 1]
            } else {
                fi += 1;
                f[fi - 1]
            };
            let (qn, hh) = two_sum(q, next);
            q = qn;
            if hh != 0.0 {
                h.push(hh);
            }
        }
        if q != 0.0 || h.is_empty() {
            h.push(q);
        }
        Expansion(h)
    }

    /// Exact `-self`.
    pub fn neg(&self) -> Expansion {
        Expansion(self.0.iter().map(|x| -x).collect())
    }

    /// Exact `self - other`.
    pub fn sub(&self, other: &Expansion) -> Expansion {
        self.add(&other.neg())
    }

    /// Exact `self * b` for one `f64` (Shewchuk's scale expansion with zero elimination).
    pub fn scale(&self, b: f64) -> Expansion {
        let e = &self.0;
        let mut h = Vec::with_capacity(2 * e.len());
        let (mut q, hh) = two_product(e[0], b);
        if hh != 0.0 {
            h.push(hh);
        }
        for &en in &e[1..] {
            let (p1, p0) = two_product(en, b);
            let (sum, hh) = two_sum(q, p0);
            if hh != 0.0 {
                h.push(hh);
            }
            let (qn, hh) = fast_two_sum(p1, sum);
            q = qn;
            if hh != 0.0 {
                h.push(hh);
            }
        }
        if q != 0.0 || h.is_empty() {
            h.push(q);
        }
        Expansion(h)
    }

    /// Exact `self * other`: the sum of `self` scaled by each component of `other`.
    pub fn mul(&self, other: &Expansion) -> Expansion {
        let mut acc = self.scale(other.0[0]);
        for &c in &other.0[1..] {
            acc = acc.add(&self.scale(c));
        }
        acc
    }
}

/// Allocation-free `h = e + f` (fast expansion sum with zero elimination); `h` must hold
/// `e.len() + f.len()` components. Returns the length of `h` (at least 1).
pub fn sum_into(e: &[f64], f: &[f64], h: &mut [f64]) -> usize {
    let (mut ei, mut fi, mut hi) = (0usize, 0usize, 0usize);
    let (el, fl) = (e.len(), f.len());
    let mut q;
    if fi >= fl || (ei < el && ((f[fi] > e[ei]) == (f[fi] > -e[ei]))) {
        q = e[ei];
        ei += 1;
    } else {
        q = f[fi];
        fi += 1;
    }
    while ei < el || fi < fl {
        let next = if fi >= fl || (ei < el && ((f[fi] > e[ei]) == (f[fi] > -e[ei]))) {
            ei += 1;
            e[ei - 1]
        } else {
            fi += 1;
            f[fi - 1]
        };
        let (qn, hh) = two_sum(q, next);
        q = qn;
        if hh != 0.0 {
            h[hi] = hh;
            hi += 1;
        }
    }
    if q != 0.0 || hi == 0 {
        h[hi] = q;
        hi += 1;
    }
    hi
}

/// Allocation-free `h = e * b`; `h` must hold `2 * e.len()` components. Returns its length.
pub fn scale_into(e: &[f64], b: f64, h: &mut [f64]) -> usize {
    let mut hi = 0usize;
    let (mut q, hh) = two_product(e[0], b);
    if hh != 0.0 {
        h[hi] = hh;
        hi += 1;
    }
    for &en in &e[1..] {
        let (p1, p0) = two_product(en, b);
        let (sum, hh) = two_sum(q, p0);
        if hh != 0.0 {
            h[hi] = hh;
            hi += 1;
        }
        let (qn, hh) = fast_two_sum(p1, sum);
        q = qn;
        if hh != 0.0 {
            h[hi] = hh;
            hi += 1;
        }
    }
    if q != 0.0 || hi == 0 {
        h[hi] = q;
        hi += 1;
    }
    hi
}

/// Allocation-free `h = e * f`, using the scratch `t1` (`2 |e|`) and `t2` (`2 |e| |f|`);
/// `h` must hold `2 |e| |f|` components. Returns its length.
pub fn mul_into(e: &[f64], f: &[f64], h: &mut [f64], t1: &mut [f64], t2: &mut [f64]) -> usize {
    let mut hl = scale_into(e, f[0], h);
    for &c in &f[1..] {
        let l1 = scale_into(e, c, t1);
        let l2 = sum_into(&h[..hl], &t1[..l1], t2);
        h[..l2].copy_from_slice(&t2[..l2]);
        hl = l2;
    }
    hl
}

/// Sign of an expansion slice.
#[inline]
pub fn sign_of_slice(e: &[f64]) -> i32 {
    let top = e.last().copied().unwrap_or(0.0);
    if top > 0.0 {
        1
    } else if top < 0.0 {
        -1
    } else {
        0
    }
}

/// Exact `a * b - c * d` as an expansion of at most 4 components in `h`; returns its length.
#[inline]
pub fn two_products_diff(a: f64, b: f64, c: f64, d: f64, h: &mut [f64; 4]) -> usize {
    let (x1, x0) = two_product(a, b);
    let (y1, y0) = two_product(c, d);
    sum_into(&[x0, x1], &[-y0, -y1], h)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sums_and_products_are_exact() {
        // (1 + 2^-60) * (1 - 2^-60) = 1 - 2^-120, far below one f64's precision.
        let a = Expansion::from_f64(1.0).add(&Expansion::from_f64(2f64.powi(-60)));
        let b = Expansion::from_f64(1.0).sub(&Expansion::from_f64(2f64.powi(-60)));
        let p = a.mul(&b);
        let r = p.sub(&Expansion::from_f64(1.0));
        assert_eq!(r.sign(), -1);
        assert_eq!(r.estimate(), -(2f64.powi(-120)));
        let z = p
            .sub(&Expansion::from_f64(1.0))
            .add(&Expansion::from_f64(2f64.powi(-120)));
        assert_eq!(z.sign(), 0);
    }

    #[test]
    fn two_product_and_diff_are_exact() {
        let (x, y) = two_product(0.1, 0.3);
        // 0.1 * 0.3 in exact arithmetic differs from its rounding; x + y recovers it.
        assert!(y != 0.0);
        assert_eq!(x, 0.1 * 0.3);
        let (d, e) = two_diff(1e16, 1.0);
        assert_eq!(d + e, d);
        assert_eq!(Expansion::diff(1e16, 1.0).sign(), 1);
        assert_eq!(Expansion::diff(1.0, 1.0).sign(), 0);
    }
}
