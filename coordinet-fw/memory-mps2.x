/* Arm MPS2 (AN500 Cortex-M7, AN386 Cortex-M4F) as modelled by QEMU: 4 MiB ZBT SSRAM1 at 0x0 for
   code and read-only data (the conformance fixtures are large), 4 MiB ZBT SSRAM2/3 for data and
   stack. cortex-m-rt puts the stack at the top of RAM, growing down towards .bss. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}
