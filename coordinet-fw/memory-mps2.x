/* Arm MPS2 (AN500 Cortex-M7, AN386 Cortex-M4F) as modelled by QEMU: 4 MiB ZBT SSRAM1 at 0x0 for
   code and read-only data (the conformance fixtures are large), 4 MiB ZBT SSRAM2/3 for data and
   stack. cortex-m-rt puts the stack at the top of RAM, growing down towards .bss.

   MODEL is the model's own region (src/model_region.rs): nothing is linked into it; the model
   image is flashed there separately (QEMU: -device loader,file=model.bin,addr=0x00300000). */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 3M
  MODEL : ORIGIN = 0x00300000, LENGTH = 1M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}

__model_region_start = ORIGIN(MODEL);
__model_region_end = ORIGIN(MODEL) + LENGTH(MODEL);
