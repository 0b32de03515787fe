/* Arm MPS3 AN547 (SSE-300, Cortex-M55) as modelled by QEMU 7.2.
 *
 * The core boots in the Secure state and reads its initial SP and PC from address 0 (init-svtor),
 * the 512 KiB ITCM, which is too small for the suite's fixtures. So only an 8-byte boot vector
 * goes to the ITCM (through its Secure alias 0x10000000); the image itself, with cortex-m-rt's
 * full vector table, goes to the Secure alias of the 8 MiB QSPI flash (0x38000000; a ROM in
 * QEMU), and the reset handler points VTOR at that table (cortex-m-rt feature `set-vtor`).
 * Data and stack live in the Secure alias of the 4 MiB SRAM 2 (0x31000000); MSPLIM is set to
 * the bottom of the stack (feature `set-msplim`), so a stack overflow faults instead of silently
 * overwriting .bss.
 *
 * MODEL is the model's own region (src/model_region.rs), the top 1 MiB of the QSPI flash.
 */
MEMORY
{
  BOOT  : ORIGIN = 0x10000000, LENGTH = 8
  FLASH : ORIGIN = 0x38000000, LENGTH = 7M
  MODEL : ORIGIN = 0x38700000, LENGTH = 1M
  RAM   : ORIGIN = 0x31000000, LENGTH = 4M
}

__model_region_start = ORIGIN(MODEL);
__model_region_end = ORIGIN(MODEL) + LENGTH(MODEL);

SECTIONS
{
  .boot_vector ORIGIN(BOOT) :
  {
    LONG(_stack_start & 0xFFFFFFF8);
    LONG(Reset | 1);
  } > BOOT
}
