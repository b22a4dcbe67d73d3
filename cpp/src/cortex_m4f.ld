/* Linker script of the firmware example: a Cortex-M4F with the budget as its memory, so the link itself
 * fails when the observer does not fit: 16 KB flash, 4 KB RAM (data + bss + the stack reserved below)
 * for the paper's PI; a larger model's budget with -Wl,--defsym=_flash_size=N,--defsym=_ram_size=N. */
ENTRY(Reset_Handler)

MEMORY
{
  FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = DEFINED(_flash_size) ? _flash_size : 16K
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = DEFINED(_ram_size) ? _ram_size : 4K
}

/* Stack reserved for main + the sample interrupt (checked against -fstack-usage by
 * tools/firmware_check.sh): 1.5 KB, main's start at rest (piezo_uio_start_at_rest: the search's
 * curves, ~0.4 KB) below the interrupt's step. */
_stack_size = DEFINED(_stack_size) ? _stack_size : 0x600;

SECTIONS
{
  .isr_vector : { KEEP(*(.isr_vector)) } > FLASH
  .text :
  {
    *(.text*)
    *(.rodata*)
    . = ALIGN(4);
  } > FLASH
  .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH
  .init_array :
  {
    . = ALIGN(4);
    __init_array_start = .;
    KEEP(*(SORT(.init_array.*)))
    KEEP(*(.init_array))
    __init_array_end = .;
  } > FLASH
  _sidata = LOADADDR(.data);
  .data :
  {
    . = ALIGN(4);
    _sdata = .;
    *(.data*)
    . = ALIGN(4);
    _edata = .;
  } > RAM AT > FLASH
  .bss (NOLOAD) :
  {
    . = ALIGN(4);
    _sbss = .;
    *(.bss*)
    *(COMMON)
    . = ALIGN(4);
    _ebss = .;
  } > RAM
  .stack (NOLOAD) :
  {
    . = ALIGN(8);
    . = . + _stack_size;
    . = ALIGN(8);
    _estack = .;
  } > RAM
  /DISCARD/ : { *(.ARM.attributes) *(.comment) }
}
