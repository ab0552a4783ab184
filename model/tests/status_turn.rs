//! KUKA Status and Turn at and near the joints where they are ambiguous: the values KUKA's
//! tables give (KUKA, *Expert Programming, KSS Release 5.2*, "Status and Turn", tables 2
//! and 3: Turn bit i−1 = 0 for Ai ≥ 0°, 1 for Ai < 0°; Status bit 2 = 0 for 0° ≤ A5 < 180°,
//! 1 for −180° ≤ A5 < 0°), 0° within `KUKA_ZERO_BAND_RAD` counting as 0°.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::expect_used)]

use navtwin_core::device::{KUKA_ZERO_BAND_RAD, kuka_turn, kuka_wrist_bit};
use navtwin_core::{CartesianTarget, Joints};
use navtwin_model::ik::Kr6Ik;
use navtwin_model::kr6::Kr6;

fn deg(q: [f64; 6]) -> Joints {
    q.map(f64::to_radians)
}

fn model() -> (Kr6, Kr6Ik) {
    let kr6 = Kr6::load().expect("bundled URDF loads");
    let ik = Kr6Ik::new(&kr6).expect("KR6 is an OPW chain");
    (kr6, ik)
}

/// Far outside the band, well inside the rounding of nothing: 0.001°.
const CLEAR: f64 = 1e-3 * std::f64::consts::PI / 180.0;

#[test]
fn turn_bits_follow_kukas_table_with_zero_counting_as_positive() {
    // Home (0, −90, 90, 0, 0, 0)°: only A2 < 0 → T = 2 (KUKA's usual "S 2, T 2" home).
    assert_eq!(kuka_turn(&deg([0.0, -90.0, 90.0, 0.0, 0.0, 0.0])), 0b10);
    // Each axis alone negative sets its own bit.
    for i in 0..6 {
        let mut q = [0.0; 6];
        q[i] = -CLEAR;
        assert_eq!(kuka_turn(&q), 1 << i, "A{}", i + 1);
        q[i] = CLEAR;
        assert_eq!(kuka_turn(&q), 0, "A{}", i + 1);
    }
    // Exactly 0° is "≥ 0°"; so is −0.0 and anything inside the band (the solver's ±1e-16
    // for a flange pointing down, the wire's ±1e-8 rad).
    for a4 in [0.0, -0.0, -1e-16, -1e-9, -0.5 * KUKA_ZERO_BAND_RAD] {
        assert_eq!(
            kuka_turn(&[0.3, -1.2, 1.4, a4, 1.1, 0.2]),
            0b10,
            "A4 = {a4:e}"
        );
    }
    assert_eq!(
        kuka_turn(&[0.3, -1.2, 1.4, -2.0 * KUKA_ZERO_BAND_RAD, 1.1, 0.2]),
        0b1010
    );
    // A6 at ±180° is a sign, not an ambiguity: −180° is < 0°.
    assert_eq!(
        kuka_turn(&deg([0.0, -90.0, 90.0, 0.0, 45.0, -180.0])),
        0b100010
    );
    assert_eq!(kuka_turn(&deg([0.0, -90.0, 90.0, 0.0, 45.0, 180.0])), 0b10);
}

#[test]
fn status_bit_2_follows_kukas_table_at_and_near_a5_zero() {
    for (a5_deg, bit) in [
        (0.0, 0),
        (-1e-9_f64.to_degrees(), 0),
        (-0.001, 4),
        (0.001, 0),
        (90.0, 0),
        (-90.0, 4),
        (179.999, 0),
        (180.0, 4),
        (-180.0, 4),
        (-180.001, 0),
    ] {
        assert_eq!(kuka_wrist_bit(a5_deg.to_radians()), bit, "A5 = {a5_deg}°");
    }
    let (kr6, ik) = model();
    // The model's Status uses it: home's wrist is straight (A5 = 0°): S = 2, not 6.
    let home = deg([0.0, -90.0, 90.0, 0.0, 0.0, 0.0]);
    assert_eq!(ik.status(&kr6, &home), 2);
    let mut bent = home;
    bent[4] = -CLEAR;
    assert_eq!(ik.status(&kr6, &bent), 6);
    bent[4] = -1e-12;
    assert_eq!(ik.status(&kr6, &bent), 2);
}

#[test]
fn a4_at_zero_has_one_turn_whichever_side_of_zero_the_solver_lands() {
    let (kr6, ik) = model();
    // A4 = 0° exactly (the flange's axis in A1's vertical plane, as with the grid's flange
    // pointing down): the pose solves back to A4 ≈ 0 on either side, and the branch the
    // plan reports and the one a second solve accepts are the same.
    let q = deg([10.0, -60.0, 100.0, 0.0, 50.0, 10.0]);
    let e6 = ik.e6pos(&kr6, &q);
    assert_eq!((e6.status, e6.turn), (2, 0b10));
    for a4 in [-1e-12, 1e-12] {
        let mut near = q;
        near[3] = a4;
        let target = ik.e6pos(&kr6, &near).to_target().unwrap();
        assert_eq!(target.turn, Some(0b10), "A4 = {a4:e}");
        let back = ik.choose(&kr6, &target, &q).unwrap();
        assert!((0..6).all(|i| (back.joints[i] - q[i]).abs() < 1e-9));
    }
    // Asking for A4 < 0 there finds no branch: −360° is outside A4's limits.
    let wrong = CartesianTarget {
        turn: Some(0b1010),
        ..e6.to_target().unwrap()
    };
    assert!(ik.choose(&kr6, &wrong, &q).is_err());
}
