//! Cortex-M startup (ARMv7E-M and ARMv8-M Mainline) and ARM semihosting (`bkpt 0xab`).

/// The emulated machine this build's linker script describes.
#[cfg(not(fw_v8m))]
pub const MACHINE: &str = "qemu mps2-an386 (Cortex-M4F)";
/// The emulated machine this build's linker script describes.
#[cfg(fw_v8m)]
pub const MACHINE: &str = "qemu mps2-an505 (Cortex-M33)";

// Vector table: initial stack pointer, reset, then every exception to `tpcn_fault` (no interrupt is enabled).
// Reset: FPU on (CPACR CP10/CP11 full access), on ARMv8-M the main stack limit (a stack overflow faults instead
// of writing past the stack), copy `.data`, zero `.bss`, call `tpcn_main`.
core::arch::global_asm!(
    r#"
    .section .vector_table, "a"
    .global __vectors
__vectors:
    .word __stack_top
    .word tpcn_reset
    .rept 14
    .word tpcn_fault
    .endr

    .section .text.tpcn_reset, "ax"
    .syntax unified
    .global tpcn_reset
    .type tpcn_reset, %function
    .thumb_func
tpcn_reset:
    ldr r0, =0xE000ED88
    ldr r1, [r0]
    orr r1, r1, #(0xF << 20)
    str r1, [r0]
    dsb
    isb
    bl tpcn_stack_limit
    ldr r0, =__sdata
    ldr r1, =__edata
    ldr r2, =__sidata
1:  cmp r0, r1
    bhs 2f
    ldr r3, [r2], #4
    str r3, [r0], #4
    b 1b
2:  ldr r0, =__sbss
    ldr r1, =__ebss
    movs r2, #0
3:  cmp r0, r1
    bhs 4f
    str r2, [r0], #4
    b 3b
4:  bl tpcn_main
    b .

    .global tpcn_fault
    .type tpcn_fault, %function
    .thumb_func
tpcn_fault:
    movs r0, #0x18
    ldr r1, =0x20024
    bkpt 0xab
    b .
"#
);

// ARMv8-M: the main stack limit register (a push below `__stack_bottom` raises a fault).
#[cfg(fw_v8m)]
core::arch::global_asm!(
    r#"
    .section .text.tpcn_stack_limit, "ax"
    .syntax unified
    .type tpcn_stack_limit, %function
    .thumb_func
tpcn_stack_limit:
    ldr r0, =__stack_bottom
    msr MSPLIM, r0
    bx lr
"#
);
// ARMv7E-M has no stack limit register: the linker script puts the stack at the bottom of RAM, below which the
// map has no memory, so an overflow faults there.
#[cfg(not(fw_v8m))]
core::arch::global_asm!(
    r#"
    .section .text.tpcn_stack_limit, "ax"
    .syntax unified
    .type tpcn_stack_limit, %function
    .thumb_func
tpcn_stack_limit:
    bx lr
"#
);

fn semihost(op: u32, arg: usize) -> u32 {
    let r: u32;
    // SAFETY: the semihosting trap reads the parameter block `arg` points to (valid for the call) and returns in
    // r0; under QEMU with -semihosting the debugger side is always present.
    unsafe { core::arch::asm!("bkpt 0xab", inout("r0") op => r, in("r1") arg, options(nostack)) };
    r
}

/// Writes bytes to the host's stdout (SYS_WRITE to the console handle opened from ":tt").
pub fn write(bytes: &[u8]) {
    static TT: core::sync::atomic::AtomicU32 = core::sync::atomic::AtomicU32::new(u32::MAX);
    let mut fd = TT.load(core::sync::atomic::Ordering::Relaxed);
    if fd == u32::MAX {
        let name = b":tt\0";
        let open = [name.as_ptr() as usize, 4 /* mode "w" */, 3];
        fd = semihost(0x01, open.as_ptr() as usize);
        TT.store(fd, core::sync::atomic::Ordering::Relaxed);
    }
    let block = [fd as usize, bytes.as_ptr() as usize, bytes.len()];
    semihost(0x05, block.as_ptr() as usize);
}

/// Ends the emulation: SYS_EXIT with ADP_Stopped_ApplicationExit (QEMU exits 0) or RunTimeErrorUnknown (1).
pub fn exit(ok: bool) -> ! {
    semihost(0x18, if ok { 0x20026 } else { 0x20024 });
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
