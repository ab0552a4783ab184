//! The one seeded random-number generator every navtwin draw uses.
//!
//! [`SeededRng`] is ChaCha with 12 rounds (Bernstein, "ChaCha, a variant of Salsa20",
//! 2008), as implemented by `chacha20::ChaCha12Rng` of the `chacha20` crate 0.10 (the
//! RustCrypto implementation; pinned by the workspace's `Cargo.toml` and `Cargo.lock`).
//! Seeds are expanded with `rand_core`'s `SeedableRng::seed_from_u64` (PCG32 output, rand_core
//! 0.10), so [`seeded`]`(seed)` is `ChaCha12Rng::seed_from_u64(seed)`.
//!
//! Why a named algorithm and not `rand::rngs::StdRng`: rand documents `StdRng` as
//! non-portable — any rand release may change its algorithm — while navtwin's tests assert
//! figures for fixed seeds and its Monte Carlo shards must merge byte-identically. A
//! generator named after its algorithm has a stream that only a change of that crate's
//! major version may alter. rand 0.10's `StdRng` is a thin wrapper around this same
//! `ChaCha12Rng` (with no `seed_from_u64` of its own), so the switch left every stream and
//! every asserted figure unchanged. The test below writes a few drawn numbers out: an
//! upgrade of `chacha20`, `rand_core`, `rand` or `rand_distr` that changes what a seed
//! gives fails it, before it silently moves a thesis figure.

/// The workspace's seeded generator: ChaCha12 from `chacha20` 0.10 (module doc).
///
/// Build one with [`seeded`] or with `rand::SeedableRng::seed_from_u64`; both give the
/// same stream.
pub type SeededRng = chacha20::ChaCha12Rng;

/// The generator for `seed`: `SeededRng::seed_from_u64(seed)`.
#[must_use]
pub fn seeded(seed: u64) -> SeededRng {
    rand::SeedableRng::seed_from_u64(seed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, RngExt};
    use rand_distr::{Distribution, StandardNormal};

    /// The first words of seed 2021 (the thesis run's seed) and seed 0, written out: a
    /// dependency upgrade that changes the stream fails here.
    #[test]
    fn the_stream_for_a_fixed_seed_is_pinned() {
        let mut rng = seeded(2021);
        let words: Vec<u64> = (0..3).map(|_| rng.next_u64()).collect();
        assert_eq!(words, PINNED_2021_U64);
        let mut rng = seeded(0);
        assert_eq!(rng.next_u32(), PINNED_0_U32);
    }

    /// What the studies actually draw: a uniform f64 (rand) and a standard normal
    /// (rand_distr, Ziggurat), bit for bit.
    #[test]
    fn the_uniform_and_normal_draws_for_a_fixed_seed_are_pinned() {
        let mut rng = seeded(2021);
        let u: f64 = rng.random();
        let n: f64 = StandardNormal.sample(&mut rng);
        assert_eq!(u.to_bits(), PINNED_2021_UNIFORM.to_bits(), "uniform {u:e}");
        assert_eq!(n.to_bits(), PINNED_2021_NORMAL.to_bits(), "normal {n:e}");
    }

    #[test]
    fn the_two_constructors_agree() {
        let mut a = seeded(11);
        let mut b: SeededRng = rand::SeedableRng::seed_from_u64(11);
        for _ in 0..100 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
    }

    const PINNED_2021_U64: [u64; 3] = [
        4_336_162_375_922_391_963,
        4_522_783_620_660_166_551,
        4_244_356_244_100_738_393,
    ];
    const PINNED_0_U32: u32 = 3_442_241_407;
    const PINNED_2021_UNIFORM: f64 = 0.235_063_833_411_248_15;
    const PINNED_2021_NORMAL: f64 = -0.703_829_151_592_925_9;
}
