/* STM32G474RE (RM0440 §3.3.1, DS12288 Table 2): 512 KiB flash in dual-bank
   mode (2 KiB pages), 96 KiB SRAM1+SRAM2 contiguous at 0x20000000 (CCM
   SRAM not used). The last 16 KiB of flash is the gains partition: the
   firmware never writes it; `exo-synth image` makes its contents and
   probe-rs / dfu-util flash them, so a new subject needs no firmware build.
   synth/src/image.rs holds the same address (a test checks they agree). */
MEMORY
{
  FLASH : ORIGIN = 0x08000000, LENGTH = 496K
  GAINS : ORIGIN = 0x0807C000, LENGTH = 16K
  RAM   : ORIGIN = 0x20000000, LENGTH = 96K
}

_gains_start = ORIGIN(GAINS);
_gains_len = LENGTH(GAINS);
