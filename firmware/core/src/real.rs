//! The float type the core computes in: `f32` on the board, `f64` for the reference tests.

use num_traits::Float;

/// A float the estimator, controllers and mixer are generic over.
///
/// One source for both builds: the board runs `f32`; the checkpoint tests run the same code in
/// `f64` to compare against 50-digit reference values.
pub trait Real: Float + Default + core::fmt::Debug + Send + Sync + 'static {
    /// Convert a wire or parameter value.
    fn from_f32(x: f32) -> Self;
    /// Convert for the wire (telemetry).
    fn as_f32(self) -> f32;
    /// Square root; one `VSQRT` instruction on a Cortex-M4F instead of libm's software routine.
    fn square_root(self) -> Self;
}

impl Real for f32 {
    #[inline(always)]
    fn from_f32(x: f32) -> Self {
        x
    }
    #[inline(always)]
    fn as_f32(self) -> f32 {
        self
    }
    #[inline(always)]
    fn square_root(self) -> Self {
        sqrt_f32(self)
    }
}

impl Real for f64 {
    #[inline(always)]
    fn from_f32(x: f32) -> Self {
        f64::from(x)
    }
    #[inline(always)]
    fn as_f32(self) -> f32 {
        self as f32
    }
    #[inline(always)]
    fn square_root(self) -> Self {
        Float::sqrt(self)
    }
}

#[cfg(all(target_arch = "arm", target_abi = "eabihf"))]
#[inline(always)]
fn sqrt_f32(x: f32) -> f32 {
    let bits: u32;
    // SAFETY: touches only the named core registers and s0, which it saves and restores; no
    // memory, no flags. Rust gates the `sreg` class on double-precision VFP, which the M4F lacks,
    // hence the trip through core registers. VSQRT is IEEE-754 correctly rounded, like libm's.
    unsafe {
        core::arch::asm!(
            "vmov {saved}, s0",
            "vmov s0, {x}",
            "vsqrt.f32 s0, s0",
            "vmov {out}, s0",
            "vmov s0, {saved}",
            x = in(reg) x.to_bits(),
            out = lateout(reg) bits,
            saved = out(reg) _,
            options(pure, nomem, nostack, preserves_flags),
        );
    }
    f32::from_bits(bits)
}

#[cfg(not(all(target_arch = "arm", target_abi = "eabihf")))]
#[inline(always)]
fn sqrt_f32(x: f32) -> f32 {
    Float::sqrt(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_root_matches_libm_in_both_widths() {
        for x in [0.0f32, 1e-30, 0.25, 2.0, 1.5e8] {
            assert_eq!(x.square_root(), libm_sqrt(x));
            assert_eq!(f64::from(x).square_root(), Float::sqrt(f64::from(x)));
        }
        assert!((-1.0f32).square_root().is_nan());
    }

    fn libm_sqrt(x: f32) -> f32 {
        Float::sqrt(x)
    }
}
