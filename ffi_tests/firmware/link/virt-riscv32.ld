/* QEMU virt (riscv32) with -bios none: RAM at 0x80000000 (128 MiB by default), execution starts there. */
MEMORY
{
  RAM (rwx) : ORIGIN = 0x80000000, LENGTH = 120M
}
STACK_SIZE = 128K;
INCLUDE ram-only.ld
