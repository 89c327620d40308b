/* QEMU's mps2-an386 (ARM AN386, Cortex-M4F): ZBT SSRAM1 4 MiB at 0x0 holds
   the code; SSRAM2/3 4 MiB at 0x20000000 the data (QEMU hw/arm/mps2.c). The
   check's flash figure leaves out the recorded inputs and the artifact, which
   a controller keeps outside its program (the gains in their partition). */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}
