//! Random streams and the exact definition of every random decision.
//!
//! Run `r` of an experiment with seed `S` draws only from its own xoshiro256++ stream, seeded
//! from `(S, r)`. Every decision turns one 64-bit draw into a result with integer arithmetic, so
//! the scalar reference and the batch kernels agree bit for bit and the number of draws per
//! decision is fixed (see the engine module for the draw schedule).

use rand_xoshiro::Xoshiro256PlusPlus;
use rand_xoshiro::rand_core::{Rng, SeedableRng};

/// The stream of run `run` of an experiment seeded with `seed`.
///
/// The 64-bit key `mix64(seed + mix64(run))` is expanded to the 256-bit state by SplitMix64
/// (`seed_from_u64`). For a fixed seed the key is a bijection of the run index, so distinct runs
/// never share a stream, and a run's stream does not depend on how many runs the experiment has.
pub fn run_stream(seed: u64, run: u64) -> Xoshiro256PlusPlus {
    Xoshiro256PlusPlus::seed_from_u64(mix64(seed.wrapping_add(mix64(run))))
}

/// The four state words of a run's stream, for engines that keep the state in arrays.
pub fn run_stream_words(seed: u64, run: u64) -> [u64; 4] {
    let bytes = run_stream(seed, run).state();
    std::array::from_fn(|i| u64::from_le_bytes(bytes[8 * i..8 * i + 8].try_into().unwrap()))
}

/// The SplitMix64 finaliser: a bijection of `u64` with good avalanche.
pub const fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
    z ^ (z >> 31)
}

/// One step of xoshiro256++ on state words kept outside the generator; identical to
/// `Xoshiro256PlusPlus::next_u64`.
#[inline(always)]
pub fn xoshiro_next(s: &mut [u64; 4]) -> u64 {
    let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
    let t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = s[3].rotate_left(45);
    result
}

/// A draw from a stream, for code that holds a generator.
pub fn draw(rng: &mut Xoshiro256PlusPlus) -> u64 {
    rng.next_u64()
}

/// A uniform value in [0, 1) with 24 bits: the top 24 bits of a draw.
#[inline(always)]
pub fn unit_f32(x: u64) -> f32 {
    (x >> 40) as f32 * (1.0 / (1u32 << 24) as f32)
}

/// The high 32 bits of a draw.
#[inline(always)]
pub const fn high(x: u64) -> u32 {
    (x >> 32) as u32
}

/// The low 32 bits of a draw.
#[inline(always)]
pub const fn low(x: u64) -> u32 {
    x as u32
}

/// A probability as an integer threshold: `rand(0,1) < p` is decided as `u < ceil(p · 2³²)` for
/// 32 uniform bits `u`, which is exactly `u · 2⁻³² < p`. `p = 0` never hits, `p = 1` always does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Chance {
    threshold: u64,
}

impl Chance {
    /// `p` must lie in [0, 1]; callers validate it first.
    pub fn new(p: f64) -> Chance {
        debug_assert!((0.0..=1.0).contains(&p), "probability {p}");
        Chance {
            threshold: (p * 4_294_967_296.0).ceil() as u64,
        }
    }

    pub const NEVER: Chance = Chance { threshold: 0 };
    pub const ALWAYS: Chance = Chance { threshold: 1 << 32 };

    #[inline(always)]
    pub fn hits(self, bits: u32) -> bool {
        (bits as u64) < self.threshold
    }

    /// The threshold itself, for branch-free kernels that compare many lanes at once.
    pub const fn threshold(self) -> u64 {
        self.threshold
    }
}

/// A uniform index in `0..n` from 32 uniform bits (multiply-shift; `n ≤ 8`, so the bias is below
/// 2⁻²⁹ and the result is a pure function of the bits).
#[inline(always)]
pub const fn pick_index(bits: u32, n: u32) -> u32 {
    ((bits as u64 * n as u64) >> 32) as u32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_state_stepping_matches_the_generator() {
        let mut rng = run_stream(7, 3);
        let mut words = run_stream_words(7, 3);
        for _ in 0..1000 {
            assert_eq!(xoshiro_next(&mut words), draw(&mut rng));
        }
    }

    #[test]
    fn streams_depend_on_seed_and_run_only() {
        assert_eq!(run_stream_words(1, 5), run_stream_words(1, 5));
        assert_ne!(run_stream_words(1, 5), run_stream_words(1, 6));
        assert_ne!(run_stream_words(1, 5), run_stream_words(2, 5));
    }

    #[test]
    fn chance_edges_and_exactness() {
        assert!(!Chance::new(0.0).hits(0));
        assert!(Chance::new(1.0).hits(u32::MAX));
        assert_eq!(Chance::new(1.0), Chance::ALWAYS);
        assert_eq!(Chance::new(0.0), Chance::NEVER);
        // u · 2⁻³² < 0.5 ⇔ u < 2³¹.
        let half = Chance::new(0.5);
        assert!(half.hits((1 << 31) - 1));
        assert!(!half.hits(1 << 31));
        // For p = 0.1 compare against the float definition around the threshold.
        let p = 0.1;
        let c = Chance::new(p);
        let t = c.threshold() as u32;
        for u in [t - 2, t - 1, t, t + 1] {
            assert_eq!(c.hits(u), (u as f64) / 4_294_967_296.0 < p, "u = {u}");
        }
    }

    #[test]
    fn pick_index_covers_the_range_uniformly() {
        for n in 1..=8u32 {
            assert_eq!(pick_index(0, n), 0);
            assert_eq!(pick_index(u32::MAX, n), n - 1);
            let mut counts = vec![0u32; n as usize];
            let mut rng = run_stream(1, n as u64);
            for _ in 0..80_000 {
                counts[pick_index(low(draw(&mut rng)), n) as usize] += 1;
            }
            let expected = 80_000.0 / n as f64;
            for c in counts {
                // 6 standard deviations of a binomial count.
                let sd = (expected * (1.0 - 1.0 / n as f64)).sqrt();
                assert!((c as f64 - expected).abs() < 6.0 * sd + 1.0, "n = {n}: {c}");
            }
        }
    }

    #[test]
    fn unit_values_lie_in_the_half_open_interval() {
        assert_eq!(unit_f32(0), 0.0);
        assert!(unit_f32(u64::MAX) < 1.0);
    }
}
