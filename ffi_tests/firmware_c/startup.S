/* Cortex-M4F startup of the C firmware (docs/EMBEDDED.md, "The C firmware"): the vector table (initial stack
 * pointer, reset, then every exception to tpcn_fault: no interrupt is enabled), the reset handler (FPU on: CPACR
 * CP10/CP11 full access, before any floating-point instruction; copy .data; zero .bss; call main) and the fault
 * handler (semihosting SYS_EXIT with RunTimeErrorUnknown: QEMU exits with status 1 instead of hanging). The symbol
 * names are those of ffi_tests/firmware/link/cortex-m.ld. */
    .syntax unified
    .cpu cortex-m4
    .thumb

    .section .vector_table, "a"
    .global __vectors
__vectors:
    .word __stack_top
    .word tpcn_reset
    .rept 14
    .word tpcn_fault
    .endr

    .section .text.tpcn_reset, "ax"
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
4:  bl main
    /* main returns 0 on success: SYS_EXIT with ADP_Stopped_ApplicationExit (QEMU exits 0), else 1 */
    ldr r1, =0x20026
    cbz r0, 5f
    ldr r1, =0x20024
5:  movs r0, #0x18
    bkpt 0xab
    b .
    .size tpcn_reset, . - tpcn_reset

    .global tpcn_fault
    .type tpcn_fault, %function
    .thumb_func
tpcn_fault:
    movs r0, #0x18
    ldr r1, =0x20024
    bkpt 0xab
    b .
    .size tpcn_fault, . - tpcn_fault

    .section .note.GNU-stack, "", %progbits
