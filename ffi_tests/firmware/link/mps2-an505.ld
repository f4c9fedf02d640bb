/* QEMU mps2-an505 (Cortex-M33, Secure state): code in ZBT SSRAM1 through its Secure alias (4 MiB at 0x10000000,
 * where the reset vector table is), the stack at the bottom of ZBT SSRAM2/3 (Secure alias, 4 MiB at 0x38000000;
 * MSPLIM is set to its bottom as well), data in the 16 MiB PSRAM at 0x80000000. */
MEMORY
{
  FLASH (rx)  : ORIGIN = 0x10000000, LENGTH = 4M
  STACK (rw)  : ORIGIN = 0x38000000, LENGTH = 4M
  RAM   (rwx) : ORIGIN = 0x80000000, LENGTH = 16M
}
STACK_SIZE = 128K;
INCLUDE cortex-m.ld
