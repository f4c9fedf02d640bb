//! Stack measurement by painting: fill the free stack below the caller with a pattern, run the forecast, find the
//! lowest word that no longer holds the pattern. The result is the bytes of stack used below the probe's own frame
//! (the closure, `predict` and everything it calls), a measurement, not an estimate.

/// Runs a closure and reports the stack it used.
pub trait Probe {
    /// Runs `f`; returns its result and the peak stack it used, bytes (0 where not measured).
    fn measure<R>(&mut self, f: impl FnOnce() -> R) -> (R, usize);
}

/// Measures nothing (reports 0).
#[derive(Clone, Copy, Debug, Default)]
pub struct NoProbe;

impl Probe for NoProbe {
    fn measure<R>(&mut self, f: impl FnOnce() -> R) -> (R, usize) {
        (f(), 0)
    }
}

/// The paint pattern.
pub const PATTERN: u32 = 0x5a17_c0de;

/// Bytes below the stack pointer left unpainted (the x86_64 red zone is 128 bytes; the other ABIs have none).
pub const GAP: usize = 256;

/// Paints `[bottom, sp - GAP)` before the closure and scans it after.
#[derive(Clone, Copy, Debug)]
pub struct Painter {
    /// Lowest address of the stack that may be painted (the stack's end).
    pub bottom: usize,
    /// Set when the closure used the whole painted range: the measurement is then only a lower bound.
    pub exhausted: bool,
}

impl Painter {
    /// A painter for a stack whose lowest usable address is `bottom`.
    pub fn new(bottom: usize) -> Painter {
        Painter { bottom: (bottom + 3) & !3, exhausted: false }
    }
}

/// The current stack pointer.
#[inline(always)]
pub fn sp() -> usize {
    let sp: usize;
    // SAFETY: reads the stack pointer register into a general register; no memory access, no side effect.
    unsafe {
        #[cfg(any(target_arch = "arm", target_arch = "aarch64"))]
        core::arch::asm!("mov {}, sp", out(reg) sp, options(nomem, nostack, preserves_flags));
        #[cfg(any(target_arch = "riscv32", target_arch = "riscv64"))]
        core::arch::asm!("mv {}, sp", out(reg) sp, options(nomem, nostack, preserves_flags));
        #[cfg(target_arch = "x86_64")]
        core::arch::asm!("mov {}, rsp", out(reg) sp, options(nomem, nostack, preserves_flags));
    }
    sp
}

#[inline(never)]
fn call<R>(f: impl FnOnce() -> R) -> R {
    f()
}

impl Probe for Painter {
    #[inline(never)]
    fn measure<R>(&mut self, f: impl FnOnce() -> R) -> (R, usize) {
        let reference = sp();
        let top = reference.saturating_sub(GAP) & !3;
        let mut a = self.bottom;
        while a < top {
            // SAFETY: `[bottom, top)` is free stack below this frame (the caller promises `bottom` is the end of
            // the current stack); nothing lives there while no function below this one runs, and no interrupt
            // handler is enabled on the targets this runs on (a Linux signal handler would only add to the use).
            unsafe { (a as *mut u32).write_volatile(PATTERN) };
            a += 4;
        }
        let r = call(f);
        let mut a = self.bottom;
        // SAFETY: the same range, read back after the closure returned.
        while a < top && unsafe { (a as *const u32).read_volatile() } == PATTERN {
            a += 4;
        }
        self.exhausted = a == self.bottom;
        (r, if a >= top { 0 } else { reference - a })
    }
}
