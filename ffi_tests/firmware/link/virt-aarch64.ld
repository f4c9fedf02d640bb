/* QEMU virt (aarch64): RAM at 0x40000000 (128 MiB by default); QEMU puts the device tree at its start, so the
 * image starts 2 MiB in. */
MEMORY
{
  RAM (rwx) : ORIGIN = 0x40200000, LENGTH = 120M
}
STACK_SIZE = 128K;
INCLUDE ram-only.ld
