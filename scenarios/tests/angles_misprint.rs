//! `scenarios/angles_misprint.toml` (issue 29.5): §7.1's angles FRE read as printed (±π/36)
//! and as the misprint the hypothesis reads (±π/9), on common seeds. The hypothesis was
//! written before any run: a 3.844 mm length error at ±20° gives ≈ 3.844 × π/9 × √2 ≈ 1.9 mm.
//! Asserted against the thesis' own band (1.945 mm ± 15 %, `thesis::FIGURES`): the printed
//! offsets fall below it, the misprint lands in it; and the compensated FRE does not rise by
//! the thesis' 15 % with the larger offsets (docs/fidelity.md, the measured gap pinned).

use navtwin_scenarios::{Size, run_trial, scenario};
use std::path::Path;

#[test]
fn read_as_twenty_degrees_the_angles_fre_is_the_thesis_one_and_the_compensated_fre_is_not() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("angles_misprint.toml");
    let s = scenario::load(&path).unwrap();
    let out = run_trial(&s, s.file.seed, Size::Ci).unwrap();
    let get = |k: &str| out.get(k).unwrap_or_else(|| panic!("{k}"));
    let band = [0.85 * 1.945, 1.15 * 1.945];
    let printed = get("printed_pi_36__robot_angles_fre_mm");
    let misprint = get("misprint_pi_9__robot_angles_fre_mm");
    assert!(
        printed < band[0],
        "±π/36 gives {printed} mm, below the band"
    );
    assert!(
        (band[0]..=band[1]).contains(&misprint),
        "±π/9 gives {misprint} mm, in the band {band:?}"
    );
    // The compensated FRE: the thesis has it 15 % above its K_T_R FRE (0.403 / 0.350); the
    // larger offsets raise the twin's by under 5 % (full size: 0.442 → 0.449 mm).
    let (c5, c20) = (
        get("printed_pi_36__compensated_fre_mm"),
        get("misprint_pi_9__compensated_fre_mm"),
    );
    assert!(c20 / c5 < 1.05, "compensated {c5} → {c20} mm");
}
