//! A small seeded pseudo-random number generator for the particle filters.
//!
//! The core has no global random state: every filter that needs random numbers owns
//! one [`Rng`], built from an explicit `u64` seed. The generator is xoshiro256++
//! (Blackman and Vigna), whose 256-bit state is filled from the seed by splitmix64,
//! as its authors recommend. Uniform numbers take the top 53 bits of a draw.
//!
//! Normal numbers come two ways:
//! * [`Rng::normal`]: Marsaglia's polar method, simple and table-free;
//! * [`Ziggurat::normal`]: Marsaglia and Tsang's ziggurat with 256 layers, which
//!   needs a 4 KiB table but almost never a logarithm or a square root. The particle
//!   filters use it: in their loop a pair of polar normals cost about 45 ns, more than
//!   everything else a particle needs (measured on the rbpf with n1 = n2 = 2).
//!
//! The transcendental functions come from `libm` in every build (with or without
//! `std`), so a seed gives the same numbers, bit for bit, on every platform and in
//! every build; nothing depends on threads. Nothing here allocates.

/// 2^-53: one unit in the last place of a 53-bit uniform number on [0, 1).
const TWO_POW_M53: f64 = 1.0 / (1u64 << 53) as f64;

/// One step of splitmix64: advances `state` and returns the next output.
#[inline]
fn splitmix64(state: &mut u64) -> u64 {
    // state <- state + golden-ratio increment; then two xor-shift-multiply rounds
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A xoshiro256++ generator with a cached second normal number.
///
/// Cloning an `Rng` clones its stream: both copies then produce the same numbers.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Rng {
    s: [u64; 4],
    // The polar method makes normal numbers in pairs; the second waits here.
    spare: f64,
    has_spare: bool,
}

impl Rng {
    /// A generator seeded from `seed` through splitmix64 (any `u64`, zero included).
    pub fn new(seed: u64) -> Rng {
        let mut sm = seed;
        let s = [splitmix64(&mut sm), splitmix64(&mut sm), splitmix64(&mut sm), splitmix64(&mut sm)];
        Rng { s, spare: 0.0, has_spare: false }
    }

    /// A generator with the given raw xoshiro256++ state (not all zero), for checking
    /// the generator against published sequences. Returns `None` for the all-zero
    /// state, from which xoshiro never leaves.
    pub fn from_state(s: [u64; 4]) -> Option<Rng> {
        if s == [0; 4] {
            None
        } else {
            Some(Rng { s, spare: 0.0, has_spare: false })
        }
    }

    /// The next 64 random bits.
    #[inline(always)]
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        // output = rotl(s0 + s3, 23) + s0
        let out = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        // the xoshiro linear transition of the state
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        out
    }

    /// A uniform number on [0, 1) with 53 random bits.
    #[inline(always)]
    pub fn uniform(&mut self) -> f64 {
        // u = floor(bits / 2^11) * 2^-53
        (self.next_u64() >> 11) as f64 * TWO_POW_M53
    }

    /// A standard normal number (Marsaglia's polar method; pairs, the second cached).
    #[inline(always)]
    pub fn normal(&mut self) -> f64 {
        if self.has_spare {
            self.has_spare = false;
            return self.spare;
        }
        let (a, b) = self.normal_pair();
        self.spare = b;
        self.has_spare = true;
        a
    }

    /// Two independent standard normal numbers, from a fresh pair of draws (the cached
    /// spare, if any, is left where it is).
    #[inline(always)]
    pub fn normal_pair(&mut self) -> (f64, f64) {
        loop {
            // a point uniform in the square [-1, 1)^2
            let a = 2.0 * self.uniform() - 1.0;
            let b = 2.0 * self.uniform() - 1.0;
            // s = a^2 + b^2; keep the point when it lies inside the unit disc (not at 0)
            let s = a * a + b * b;
            if s < 1.0 && s > 0.0 {
                // f = sqrt(-2 ln s / s): the radius that makes (a f, b f) standard normal
                let f = libm::sqrt(-2.0 * libm::log(s) / s);
                return (a * f, b * f);
            }
        }
    }

    /// Fills `out` with standard normal numbers, in order.
    #[inline]
    pub fn fill_normal(&mut self, out: &mut [f64]) {
        for z in out.iter_mut() {
            *z = self.normal();
        }
    }
}

/// The base of the 256-layer ziggurat for f(x) = exp(-x^2 / 2): the right edge r of
/// the bottom rectangle, beyond which lies the tail (Marsaglia and Tsang, 2000).
const ZIG_R: f64 = 3.654_152_885_361_009;
/// Number of layers.
const ZIG_LAYERS: usize = 256;

/// The tables of a 256-layer ziggurat for the standard normal distribution.
///
/// The area under f(x) = exp(-x^2 / 2), x >= 0, is cut into 256 horizontal layers of
/// equal area V: layer i spans the heights f(x_i) .. f(x_{i+1}) and the abscissae
/// 0 .. x_i, with x_1 = r, x_256 = 0, and the bottom layer made of the rectangle
/// [0, r] x [0, f(r)] plus the tail beyond r (x_0 = V / f(r) is its equivalent width).
/// A draw picks a layer and a point in it; the point is under the curve without any
/// further test when x < x_{i+1}, which happens about 99 % of the time.
#[derive(Debug, Clone)]
pub struct Ziggurat {
    x: [f64; ZIG_LAYERS + 1],
    f: [f64; ZIG_LAYERS + 1],
}

impl Default for Ziggurat {
    fn default() -> Self {
        Ziggurat::new()
    }
}

impl Ziggurat {
    /// Computes the tables (a few microseconds).
    pub fn new() -> Ziggurat {
        let f = |x: f64| libm::exp(-0.5 * x * x);
        let r = ZIG_R;
        // V = r f(r) + integral_r^inf f = r f(r) + sqrt(pi / 2) erfc(r / sqrt(2))
        let v = r * f(r) + libm::sqrt(core::f64::consts::FRAC_PI_2) * libm::erfc(r * core::f64::consts::FRAC_1_SQRT_2);
        let mut z = Ziggurat { x: [0.0; ZIG_LAYERS + 1], f: [0.0; ZIG_LAYERS + 1] };
        // x_0 = V / f(r): the width of a rectangle of height f(r) and area V
        z.x[0] = v / f(r);
        z.x[1] = r;
        for i in 1..ZIG_LAYERS - 1 {
            // equal areas: x_i (f(x_{i+1}) - f(x_i)) = V, so x_{i+1} = f^-1(f(x_i) + V / x_i)
            let h = (f(z.x[i]) + v / z.x[i]).min(1.0);
            z.x[i + 1] = libm::sqrt(-2.0 * libm::log(h));
        }
        z.x[ZIG_LAYERS] = 0.0;
        for i in 1..=ZIG_LAYERS {
            z.f[i] = f(z.x[i]);
        }
        // f[0] is the bottom of the bottom layer
        z.f[0] = 0.0;
        z
    }

    /// A standard normal number drawn with `rng`.
    #[inline(always)]
    pub fn normal(&self, rng: &mut Rng) -> f64 {
        loop {
            let bits = rng.next_u64();
            // layer from the low 8 bits, sign from bit 8, position from the top 53
            let i = (bits & 0xff) as usize;
            let sign = if bits & 0x100 == 0 { 1.0 } else { -1.0 };
            // x = u x_i with u uniform on [0, 1)
            let x = (bits >> 11) as f64 * TWO_POW_M53 * self.x[i];
            if x < self.x[i + 1] {
                return sign * x;
            }
            if let Some(x) = self.edge(rng, i, x) {
                return sign * x;
            }
        }
    }

    /// The rare cases: the tail (bottom layer, x >= r) and the wedge between the
    /// rectangle [0, x_{i+1}] and the curve. `None` means: reject and draw again.
    #[cold]
    #[inline(never)]
    fn edge(&self, rng: &mut Rng, i: usize, x: f64) -> Option<f64> {
        if i == 0 {
            // Marsaglia's tail method: a = -ln(U1) / r, b = -ln(U2), accept when 2 b > a^2;
            // then r + a follows f restricted to x > r
            loop {
                let a = -libm::log(1.0 - rng.uniform()) / ZIG_R;
                let b = -libm::log(1.0 - rng.uniform());
                if 2.0 * b > a * a {
                    return Some(ZIG_R + a);
                }
            }
        }
        // a height uniform in the layer, f(x_i) .. f(x_{i+1}); accept when under f(x)
        let y = self.f[i] + rng.uniform() * (self.f[i + 1] - self.f[i]);
        if y < libm::exp(-0.5 * x * x) {
            Some(x)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xoshiro_matches_the_published_sequence() {
        // the reference implementation's output from the state {1, 2, 3, 4}
        let mut r = Rng::from_state([1, 2, 3, 4]).unwrap();
        let expected: [u64; 10] = [
            41943041,
            58720359,
            3588806011781223,
            3591011842654386,
            9228616714210784205,
            9973669472204895162,
            14011001112246962877,
            12406186145184390807,
            15849039046786891736,
            10450023813501588000,
        ];
        for e in expected {
            assert_eq!(r.next_u64(), e);
        }
        assert!(Rng::from_state([0; 4]).is_none());
    }

    #[test]
    fn splitmix_matches_the_published_sequence() {
        // splitmix64 from the seed 1234567, as published with the reference code
        let mut s = 1234567u64;
        let expected: [u64; 5] =
            [6457827717110365317, 3203168211198807973, 9817491932198370423, 4593380528125082431, 16408922859458223821];
        for e in expected {
            assert_eq!(splitmix64(&mut s), e);
        }
    }

    #[test]
    fn seeded_streams_repeat_and_differ() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        let mut c = Rng::new(8);
        let mut same = true;
        for _ in 0..1000 {
            let (x, y, z) = (a.normal(), b.normal(), c.normal());
            assert_eq!(x.to_bits(), y.to_bits());
            same &= x == z;
        }
        assert!(!same);
        // seed 0 is a valid seed (splitmix64 never gives the all-zero state from it)
        let mut z = Rng::new(0);
        assert_ne!(z.next_u64(), 0);
    }

    /// Kolmogorov-Smirnov distance of `z` from the standard normal distribution.
    #[cfg(feature = "std")]
    fn ks_normal(z: &mut [f64]) -> f64 {
        z.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let n = z.len() as f64;
        let mut d: f64 = 0.0;
        for (k, &v) in z.iter().enumerate() {
            // Phi(v) = erfc(-v / sqrt 2) / 2
            let cdf = 0.5 * libm::erfc(-v * core::f64::consts::FRAC_1_SQRT_2);
            d = d.max((cdf - k as f64 / n).abs()).max(((k + 1) as f64 / n - cdf).abs());
        }
        d
    }

    #[test]
    #[cfg(feature = "std")] // collects into a Vec
    fn both_normal_generators_follow_the_normal_distribution() {
        let zig = Ziggurat::new();
        // the table closes: the top layer has the area of the others
        assert!(zig.x[255] > 0.0 && zig.x[255] < 0.25);
        let n = 200_000;
        let mut r = Rng::new(99);
        let mut a: std::vec::Vec<f64> = (0..n).map(|_| zig.normal(&mut r)).collect();
        let mut b: std::vec::Vec<f64> = (0..n).map(|_| r.normal()).collect();
        // KS critical value at 0.1 %: 1.95 / sqrt(n) = 0.0044
        assert!(ks_normal(&mut a) < 0.0044);
        assert!(ks_normal(&mut b) < 0.0044);
        // tails: P(|z| > 3.6541...) = 2.58e-4, so about 52 of them, and some beyond 4
        let tail = a.iter().filter(|v| v.abs() > ZIG_R).count();
        assert!((25..90).contains(&tail), "{tail}");
        assert!(a.iter().any(|v| v.abs() > 4.0));
        let mean = a.iter().sum::<f64>() / n as f64;
        let var = a.iter().map(|v| v * v).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.012 && (var - 1.0).abs() < 0.016);
    }

    #[test]
    fn uniform_and_normal_moments() {
        let mut r = Rng::new(2024);
        let n = 200_000;
        let (mut su, mut sn, mut sn2, mut sn4) = (0.0, 0.0, 0.0, 0.0);
        for _ in 0..n {
            let u = r.uniform();
            assert!((0.0..1.0).contains(&u));
            su += u;
            let z = r.normal();
            sn += z;
            sn2 += z * z;
            sn4 += z * z * z * z;
        }
        let nf = n as f64;
        // standard errors: 0.29/sqrt(n) = 6.5e-4, 1/sqrt(n) = 2.2e-3, sqrt(2/n) = 3.2e-3,
        // sqrt(96/n) = 0.022; the bounds are about five of them
        assert!((su / nf - 0.5).abs() < 3e-3);
        assert!((sn / nf).abs() < 1.2e-2);
        assert!((sn2 / nf - 1.0).abs() < 1.6e-2);
        assert!((sn4 / nf - 3.0).abs() < 0.11);
    }
}
