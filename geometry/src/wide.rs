//! Fixed-width 320-bit two's-complement integers for the integer stage of the power test.
//!
//! Arithmetic wraps modulo 2^320 (a ring), so sums and products of any signs are right modulo
//! 2^320; a caller that knows the exact result lies in (-2^319, 2^319) reads its true sign from
//! the top bit. Products are formed from magnitudes of the exact limb counts needed (the operands
//! here are at most 3 limbs), which keeps a power test to a few dozen 64-bit multiplications.

/// Number of 64-bit limbs.
const LIMBS: usize = 5;

/// A 320-bit integer in two's complement, least significant limb first.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct I320([u64; LIMBS]);

impl I320 {
    /// Zero.
    #[cfg(test)]
    pub const ZERO: I320 = I320([0; LIMBS]);

    /// Sign-extends an `i128`.
    #[cfg(test)]
    pub fn from_i128(v: i128) -> I320 {
        let fill = if v < 0 { u64::MAX } else { 0 };
        I320([v as u64, (v >> 64) as u64, fill, fill, fill])
    }

    /// `self + other` modulo 2^320.
    #[inline]
    pub fn add(self, other: I320) -> I320 {
        let mut r = [0u64; LIMBS];
        let mut carry = false;
        for (k, limb) in r.iter_mut().enumerate() {
            let (s1, c1) = self.0[k].overflowing_add(other.0[k]);
            let (s2, c2) = s1.overflowing_add(u64::from(carry));
            *limb = s2;
            carry = c1 || c2;
        }
        I320(r)
    }

    /// `-self` modulo 2^320.
    #[inline]
    pub fn neg(self) -> I320 {
        let mut r = [0u64; LIMBS];
        let mut carry = true;
        for (k, limb) in r.iter_mut().enumerate() {
            let (s, c) = (!self.0[k]).overflowing_add(u64::from(carry));
            *limb = s;
            carry = c;
        }
        I320(r)
    }

    /// `self - other` modulo 2^320.
    #[inline]
    pub fn sub(self, other: I320) -> I320 {
        self.add(other.neg())
    }

    /// -1, 0 or 1, reading the value as a signed 320-bit integer.
    #[inline]
    pub fn sign(self) -> i32 {
        if (self.0[LIMBS - 1] as i64) < 0 {
            -1
        } else if self.0.iter().all(|&x| x == 0) {
            0
        } else {
            1
        }
    }

    /// Sign and magnitude, the magnitude in its lowest `N` limbs (the caller guarantees that
    /// `|self| < 2^(64 N)`).
    #[inline]
    fn sign_magnitude<const N: usize>(self) -> (bool, [u64; N]) {
        let negative = (self.0[LIMBS - 1] as i64) < 0;
        let m = if negative { self.neg() } else { self };
        let mut r = [0u64; N];
        r.copy_from_slice(&m.0[..N]);
        (negative, r)
    }
}

/// Magnitude `|a| |b|` of limb arrays (schoolbook, exact: `A + B <= LIMBS`).
#[inline]
fn mul_magnitudes<const A: usize, const B: usize>(a: &[u64; A], b: &[u64; B]) -> [u64; LIMBS] {
    let mut r = [0u64; LIMBS];
    for i in 0..A {
        let mut carry = 0u128;
        for j in 0..B {
            let t = u128::from(a[i]) * u128::from(b[j]) + u128::from(r[i + j]) + carry;
            r[i + j] = t as u64;
            carry = t >> 64;
        }
        if i + B < LIMBS {
            r[i + B] = carry as u64;
        }
    }
    r
}

/// Splits an `i128` into sign and two-limb magnitude.
#[inline]
fn i128_sign_magnitude(v: i128) -> (bool, [u64; 2]) {
    let m = v.unsigned_abs();
    (v < 0, [m as u64, (m >> 64) as u64])
}

/// Applies a sign to a magnitude.
#[inline]
fn signed(negative: bool, m: [u64; LIMBS]) -> I320 {
    if negative {
        I320(m).neg()
    } else {
        I320(m)
    }
}

/// Exact `a * b` for `|a| < 2^63`, any `i128` `b`.
#[inline]
pub(crate) fn mul_i64_i128(a: i64, b: i128) -> I320 {
    let (sb, mb) = i128_sign_magnitude(b);
    let ma = [a.unsigned_abs()];
    signed((a < 0) != sb, mul_magnitudes(&ma, &mb))
}

/// Exact `a * b` for an `i128` `a` and `|b| < 2^192`.
#[inline]
pub(crate) fn mul_i128_wide(a: i128, b: I320) -> I320 {
    let (sa, ma) = i128_sign_magnitude(a);
    let (sb, mb) = b.sign_magnitude::<3>();
    signed(sa != sb, mul_magnitudes(&ma, &mb))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ring_arithmetic_matches_i128_where_it_fits() {
        let vals: [i128; 7] = [
            0,
            1,
            -1,
            12345,
            -987654321,
            i64::MAX as i128,
            -(1i128 << 100),
        ];
        for &a in &vals {
            for &b in &vals {
                let sum = I320::from_i128(a).add(I320::from_i128(b));
                assert_eq!(sum, I320::from_i128(a + b));
                let diff = I320::from_i128(a).sub(I320::from_i128(b));
                assert_eq!(diff, I320::from_i128(a - b));
                assert_eq!(diff.sign(), (a - b).signum() as i32);
                if a.unsigned_abs() < 1 << 63 {
                    let p = mul_i64_i128(a as i64, b);
                    if let Some(q) = a.checked_mul(b) {
                        assert_eq!(p, I320::from_i128(q));
                    }
                }
            }
        }
    }

    #[test]
    fn wide_products_are_exact() {
        // (2^100 + 3) * -(2^120 - 5) * (2^60 + 7): compare limb by limb with the expansion
        // (2^100 + 3)(2^60 + 7) = 2^160 + 7 * 2^100 + 3 * 2^60 + 21, times -(2^120 - 5).
        let x = (1i128 << 100) + 3;
        let y = (1i128 << 60) + 7;
        let xy = mul_i64_i128(y as i64, x);
        let z = -((1i128 << 120) - 5);
        let p = mul_i128_wide(z, xy);
        // Expected: -(2^120 - 5)(2^160 + 7*2^100 + 3*2^60 + 21)
        //   = -(2^280 + 7*2^220 + 3*2^180 + 21*2^120 - 5*2^160 - 35*2^100 - 15*2^60 - 105).
        let pow = |k: u32| {
            let mut r = [0u64; LIMBS];
            r[(k / 64) as usize] = 1u64 << (k % 64);
            I320(r)
        };
        let small = |v: i128| I320::from_i128(v);
        let mut e = pow(280);
        for (c, k) in [(7, 220), (3, 180), (21, 120)] {
            for _ in 0..c {
                e = e.add(pow(k));
            }
        }
        for (c, k) in [(5, 160), (35, 100), (15, 60)] {
            for _ in 0..c {
                e = e.sub(pow(k));
            }
        }
        e = e.sub(small(105));
        assert_eq!(p, e.neg());
        assert_eq!(p.sign(), -1);
        assert_eq!(I320::ZERO.sign(), 0);
    }
}
