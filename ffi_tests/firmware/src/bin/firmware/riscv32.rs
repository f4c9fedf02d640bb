//! RISC-V 32 bare-metal startup (QEMU `virt` with `-bios none`: machine mode, entered at 0x80000000) and
//! semihosting (the `slli; ebreak; srai` sequence).

/// The emulated machine this build's linker script describes.
pub const MACHINE: &str = "qemu virt (RV32IMAC, M-mode)";

// Entry: every trap to `tpcn_fault` (mtvec), stack, zero `.bss`, main.
core::arch::global_asm!(
    r#"
    .section .text.boot, "ax"
    .global _start
_start:
    la t0, tpcn_fault
    csrw mtvec, t0
    la sp, __stack_top
    la t0, __sbss
    la t1, __ebss
1:  bgeu t0, t1, 2f
    sw zero, 0(t0)
    addi t0, t0, 4
    j 1b
2:  call tpcn_main
3:  j 3b

    .section .text.tpcn_fault, "ax"
    .balign 4
tpcn_fault:
    li a0, 0x18
    li a1, 0x20024
    call tpcn_semihost
4:  j 4b

    .section .text.tpcn_semihost, "ax"
    .global tpcn_semihost
    .balign 16
tpcn_semihost:
    .option push
    .option norvc
    slli zero, zero, 0x1f
    ebreak
    srai zero, zero, 7
    .option pop
    ret
"#
);

extern "C" {
    fn tpcn_semihost(op: usize, arg: usize) -> usize;
}

fn semihost(op: usize, arg: usize) -> usize {
    // SAFETY: the semihosting trap reads the parameter block `arg` points to (valid for the call) and returns in
    // a0; under QEMU with -semihosting the debugger side is always present.
    unsafe { tpcn_semihost(op, arg) }
}

/// Writes bytes to the host's stdout (SYS_WRITE to the console handle opened from ":tt").
pub fn write(bytes: &[u8]) {
    static TT: core::sync::atomic::AtomicUsize = core::sync::atomic::AtomicUsize::new(usize::MAX);
    let mut fd = TT.load(core::sync::atomic::Ordering::Relaxed);
    if fd == usize::MAX {
        let name = b":tt\0";
        let open = [name.as_ptr() as usize, 4 /* mode "w" */, 3];
        fd = semihost(0x01, open.as_ptr() as usize);
        TT.store(fd, core::sync::atomic::Ordering::Relaxed);
    }
    let block = [fd, bytes.as_ptr() as usize, bytes.len()];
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
