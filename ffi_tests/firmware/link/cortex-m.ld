/* Sections of the Cortex-M firmware, included by the machine's script, which defines the regions FLASH (code,
 * rodata, the model, the initial .data), STACK (the stack at its bottom: an overflow runs into unmapped memory
 * and faults instead of overwriting the engine) and RAM (.data and .bss: the engine, scene and buffers), and
 * STACK_SIZE. */
ENTRY(tpcn_reset)
EXTERN(__vectors)

SECTIONS
{
  .vector_table ORIGIN(FLASH) : { KEEP(*(.vector_table)) } > FLASH
  .text : { *(.text .text.*) } > FLASH
  .rodata : ALIGN(4) { *(.rodata .rodata.*) } > FLASH
  .model : ALIGN(64) { KEEP(*(.model)) } > FLASH
  .scenes : ALIGN(8) { KEEP(*(.scenes)) } > FLASH
  .ARM.exidx : { *(.ARM.exidx .ARM.exidx.*) } > FLASH

  .stack (NOLOAD) : ALIGN(8) { __stack_bottom = .; . += STACK_SIZE; __stack_top = .; } > STACK
  .data : ALIGN(4) { __sdata = .; *(.data .data.*); . = ALIGN(4); __edata = .; } > RAM AT > FLASH
  __sidata = LOADADDR(.data);
  .bss (NOLOAD) : ALIGN(4) { __sbss = .; *(.bss .bss.* COMMON); . = ALIGN(4); __ebss = .; } > RAM

  ASSERT(__stack_bottom == ORIGIN(STACK), "the stack must start at the bottom of its region")

  /DISCARD/ : { *(.ARM.extab .ARM.extab.*) }
}
