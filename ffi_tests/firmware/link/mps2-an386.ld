/* QEMU mps2-an386 (Cortex-M4F): code in ZBT SSRAM1 (4 MiB at 0, the vector table at 0), the stack at the bottom
 * of ZBT SSRAM2/3 (4 MiB at 0x20000000; nothing is mapped below it), data in the 16 MiB PSRAM at 0x21000000 (the
 * default engine needs 15.9 MB). A board with less RAM uses the `small` configuration (docs/EMBEDDED.md). */
MEMORY
{
  FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
  STACK (rw)  : ORIGIN = 0x20000000, LENGTH = 4M
  RAM   (rwx) : ORIGIN = 0x21000000, LENGTH = 16M
}
STACK_SIZE = 128K;
INCLUDE cortex-m.ld
