//! AArch64 bare-metal startup (QEMU `virt`, entered at EL1 with the MMU off) and semihosting (`hlt #0xf000`).

/// The emulated machine this build's linker script describes.
pub const MACHINE: &str = "qemu virt (Cortex-A53, EL1, MMU off)";

// Entry: FP/SIMD on (CPACR_EL1.FPEN), every exception to `tpcn_fault` (VBAR_EL1), stack, zero `.bss`, main.
core::arch::global_asm!(
    r#"
    .section .text.boot, "ax"
    .global _start
_start:
    mrs x0, CPACR_EL1
    orr x0, x0, #(3 << 20)
    msr CPACR_EL1, x0
    ldr x0, =tpcn_vectors
    msr VBAR_EL1, x0
    isb
    ldr x0, =__stack_top
    mov sp, x0
    ldr x0, =__sbss
    ldr x1, =__ebss
1:  cmp x0, x1
    b.hs 2f
    str xzr, [x0], #8
    b 1b
2:  bl tpcn_main
    b .

    .section .text.tpcn_vectors, "ax"
    .balign 2048
tpcn_vectors:
    .rept 16
    .balign 128
    b tpcn_fault
    .endr

tpcn_fault:
    ldr x1, =tpcn_fault_block
    mov x0, #0x18
    hlt #0xf000
    b .

    .section .rodata.tpcn_fault_block, "a"
    .balign 8
tpcn_fault_block:
    .quad 0x20026
    .quad 3
"#
);

fn semihost(op: u64, arg: usize) -> u64 {
    let r: u64;
    // SAFETY: the semihosting trap reads the parameter block `arg` points to (valid for the call) and returns in
    // x0; under QEMU with -semihosting the debugger side is always present.
    unsafe { core::arch::asm!("hlt #0xf000", inout("x0") op => r, in("x1") arg, options(nostack)) };
    r
}

/// Writes bytes to the host's stdout (SYS_WRITE to the console handle opened from ":tt").
pub fn write(bytes: &[u8]) {
    static TT: core::sync::atomic::AtomicU64 = core::sync::atomic::AtomicU64::new(u64::MAX);
    let mut fd = TT.load(core::sync::atomic::Ordering::Relaxed);
    if fd == u64::MAX {
        let name = b":tt\0";
        let open = [name.as_ptr() as usize, 4 /* mode "w" */, 3];
        fd = semihost(0x01, open.as_ptr() as usize);
        TT.store(fd, core::sync::atomic::Ordering::Relaxed);
    }
    let block = [fd as usize, bytes.as_ptr() as usize, bytes.len()];
    semihost(0x05, block.as_ptr() as usize);
}

/// Ends the emulation: SYS_EXIT with ADP_Stopped_ApplicationExit and exit status 0 or 1 (a fault exits with 3).
pub fn exit(ok: bool) -> ! {
    let block = [0x20026usize, usize::from(!ok)];
    semihost(0x18, block.as_ptr() as usize);
    loop {
        core::hint::spin_loop();
    }
}

/// The lowest address of the stack (the linker script's `__stack_bottom`).
pub fn stack_bottom() -> usize {
    extern "C" {
        static __stack_bottom: u8;
    }
    // Only the address of the linker-defined symbol is taken, never its value.
    core::ptr::addr_of!(__stack_bottom) as usize
}
