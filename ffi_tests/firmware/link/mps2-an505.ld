/* QEMU mps2-an505 (Cortex-M33, Secure state): code in ZBT SSRAM1 through its Secure alias (4 MiB at 0x10000000,
 * where the reset vector table is), data in the 16 MiB PSRAM at 0x80000000. */
MEMORY
{
  FLASH (rx)  : ORIGIN = 0x10000000, LENGTH = 4M
  RAM   (rwx) : ORIGIN = 0x80000000, LENGTH = 16M
}
STACK_SIZE = 128K;
INCLUDE cortex-m.ld
