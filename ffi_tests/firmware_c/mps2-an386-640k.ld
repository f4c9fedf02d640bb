/* The C firmware with the small int8 engine on QEMU mps2-an386 (Cortex-M4F), confined to the memory of a real
 * Cortex-M4F microcontroller with 2 MiB of flash and 640 KiB of SRAM (e.g. STM32L4R5/L4R9): code, constants, the
 * model and the scene dump in the first 2 MiB of ZBT SSRAM1 at 0 (standing for flash), the stack at the bottom of
 * ZBT SSRAM2/3 at 0x20000000 (nothing is mapped below it: an overflow faults), then .data and .bss, 640 KiB in
 * all. The link fails if anything does not fit. Sections: ffi_tests/firmware/link/cortex-m.ld. */
MEMORY
{
  FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 2M
  STACK (rw)  : ORIGIN = 0x20000000, LENGTH = 64K
  RAM   (rwx) : ORIGIN = 0x20010000, LENGTH = 576K
}
STACK_SIZE = 64K;
INCLUDE cortex-m.ld
