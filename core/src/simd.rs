//! Run-time dispatch to AVX2 for the workspace's hot kernels: [`avx2_kernel!`](crate::avx2_kernel)
//! makes a function (or a method) that runs its body compiled for AVX2 when the CPU has it,
//! and as built (baseline x86-64, SSE2) otherwise. The pattern is that of `std::arch`'s module
//! documentation, "Dynamic CPU feature detection": `is_x86_feature_detected!` (cached by std),
//! then a call of a `#[target_feature(enable = "avx2")]` function, the one `unsafe` of each
//! kernel, whose only precondition is that detection.
//!
//! The results keep their bits: AVX2 does not enable fused multiply–adds, and rustc neither
//! fuses nor reorders floating-point operations, so the wider build computes the same
//! operations in the same order (each kernel's tests compare the two builds bit for bit:
//! the body called directly from a test is compiled for the baseline). What the width buys
//! is the layout the body chooses: lanes across independent sums or independent points, in
//! three-operand form with sixteen 4-lane registers.

/// Whether the running CPU has AVX2, i.e. whether [`avx2_kernel!`](crate::avx2_kernel)'s
/// functions run their AVX2 builds. Tests that compare the two builds assert it, so that a
/// machine without AVX2 does not pass them by comparing the baseline with itself.
pub fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `fn $name(args) -> T` (or `fn $name(&self, args) -> T` with the receiver's type given as
/// `&self: Type`) that calls `$body` (an `#[inline(always)]` function or method holding the
/// kernel) compiled for AVX2 when the CPU has it, and as built otherwise. The functions the
/// body calls should be `#[inline(always)]` too, so that they are compiled into the AVX2 copy.
///
/// ```
/// #[inline(always)]
/// fn sum_with(v: &[f64]) -> f64 {
///     v.iter().sum()
/// }
/// navtwin_core::avx2_kernel!(fn sum = sum_with(v: &[f64]) -> f64);
/// assert_eq!(sum(&[1.0, 2.0]).to_bits(), sum_with(&[1.0, 2.0]).to_bits());
/// ```
///
/// Where the compiler's vectoriser does not find the layout a kernel needs, the AVX2 build
/// can be written by hand: `fn $name = $body or $avx2(args) -> T` calls `$avx2`, a
/// `#[target_feature(enable = "avx2")]` function (whose `std::arch` intrinsics are safe
/// calls there), when the CPU has AVX2, and `$body` otherwise; a test must then compare the
/// two bit for bit.
#[macro_export]
macro_rules! avx2_kernel {
    ($(#[$attr:meta])* $vis:vis fn $name:ident = $body:ident or $avx2:ident($($arg:ident: $ty:ty),* $(,)?) -> $out:ty) => {
        $(#[$attr])*
        $vis fn $name($($arg: $ty),*) -> $out {
            #[cfg(target_arch = "x86_64")]
            if ::std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2, detected just above.
                return unsafe { $avx2($($arg),*) };
            }
            $body($($arg),*)
        }
    };
    ($(#[$attr:meta])* $vis:vis fn $name:ident = $body:ident(&self: $self_ty:ty $(, $arg:ident: $ty:ty)* $(,)?) -> $out:ty) => {
        $(#[$attr])*
        $vis fn $name(&self $(, $arg: $ty)*) -> $out {
            #[cfg(target_arch = "x86_64")]
            if ::std::arch::is_x86_feature_detected!("avx2") {
                #[target_feature(enable = "avx2")]
                fn avx2(this: &$self_ty $(, $arg: $ty)*) -> $out {
                    this.$body($($arg),*)
                }
                // SAFETY: the CPU has AVX2, detected just above.
                return unsafe { avx2(self $(, $arg)*) };
            }
            self.$body($($arg),*)
        }
    };
    ($(#[$attr:meta])* $vis:vis fn $name:ident = $body:ident($($arg:ident: $ty:ty),* $(,)?) -> $out:ty) => {
        $(#[$attr])*
        $vis fn $name($($arg: $ty),*) -> $out {
            #[cfg(target_arch = "x86_64")]
            if ::std::arch::is_x86_feature_detected!("avx2") {
                #[target_feature(enable = "avx2")]
                fn avx2($($arg: $ty),*) -> $out {
                    $body($($arg),*)
                }
                // SAFETY: the CPU has AVX2, detected just above.
                return unsafe { avx2($($arg),*) };
            }
            $body($($arg),*)
        }
    };
}
