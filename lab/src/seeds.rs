//! Seeds of trials and of the stages inside a trial, derived from one scenario seed with
//! SplitMix64 (Steele, Lea, Flood 2014, "Fast splittable pseudorandom number generators").
//!
//! * Trial `i` of a run with seed `s` gets the `(i+1)`-th output of SplitMix64 started at
//!   `s`: `mix(s + (i+1)·γ)` with γ = 0x9E3779B97F4A7C15. A single run is trial 0.
//! * A stage named `label` inside a trial with seed `t` (e.g. `"wand"`, `"point/17"`) gets
//!   `mix(t ^ fnv1a64(label))`, so adding a stage never shifts the draws of another one.

use navtwin_core::seeded::SeededRng;
use rand::SeedableRng;

/// SplitMix64's increment γ (the odd integer nearest 2⁶⁴/φ).
const GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64's output function (variant 13 of Stafford's mix).
pub fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of trial `index` of a run seeded with `seed`.
pub fn trial_seed(seed: u64, index: u64) -> u64 {
    mix(seed.wrapping_add(GAMMA.wrapping_mul(index.wrapping_add(1))))
}

/// FNV-1a 64-bit hash of a label (Fowler, Noll, Vo).
fn fnv1a64(label: &str) -> u64 {
    label.bytes().fold(0xCBF2_9CE4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01B3)
    })
}

/// The seed of the stage `label` inside a trial seeded with `seed`.
pub fn stage_seed(seed: u64, label: &str) -> u64 {
    mix(seed ^ fnv1a64(label))
}

/// A generator for the stage `label` inside a trial seeded with `seed`.
pub fn stage_rng(seed: u64, label: &str) -> SeededRng {
    SeededRng::seed_from_u64(stage_seed(seed, label))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_matches_the_reference_sequence() {
        // Reference outputs of SplitMix64 seeded with 0 (Vigna's splitmix64.c).
        assert_eq!(trial_seed(0, 0), 0xE220_A839_7B1D_CDAF);
        assert_eq!(trial_seed(0, 1), 0x6E78_9E6A_A1B9_65F4);
        assert_eq!(trial_seed(0, 2), 0x06C4_5D18_8009_454F);
    }

    #[test]
    fn stages_and_trials_are_distinct() {
        assert_ne!(stage_seed(7, "wand"), stage_seed(7, "pivot"));
        assert_ne!(trial_seed(7, 0), trial_seed(7, 1));
        assert_ne!(trial_seed(7, 0), trial_seed(8, 0));
    }
}
