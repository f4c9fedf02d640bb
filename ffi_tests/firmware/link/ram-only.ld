/* Sections of the firmware on a machine where everything is loaded into RAM by QEMU (aarch64 and riscv32 virt),
 * included by the machine's script, which defines RAM and STACK_SIZE. `.text.boot` (the entry) starts RAM. The
 * stack lies below .bss: an overflow would run into .data and the model, not into the engine; there is no MMU
 * guard, so the firmware fails when its stack painting finds the whole stack used. */
ENTRY(_start)

SECTIONS
{
  .text ORIGIN(RAM) : { KEEP(*(.text.boot)) *(.text .text.*) } > RAM
  .rodata : ALIGN(16) { *(.rodata .rodata.*) *(.srodata .srodata.*) } > RAM
  .model : ALIGN(64) { KEEP(*(.model)) } > RAM
  .scenes : ALIGN(8) { KEEP(*(.scenes)) } > RAM
  .data : ALIGN(16) { *(.data .data.*) *(.sdata .sdata.*) } > RAM
  .stack (NOLOAD) : ALIGN(16) { __stack_bottom = .; . += STACK_SIZE; __stack_top = .; } > RAM
  .bss (NOLOAD) : ALIGN(16) { __sbss = .; *(.bss .bss.* .sbss .sbss.* COMMON); . = ALIGN(16); __ebss = .; } > RAM
  /DISCARD/ : { *(.eh_frame .eh_frame_hdr) }
}
