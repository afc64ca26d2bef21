/* Example start-up (flexdesign export-c, `make cortex-m4`): minimal start-up for the Cortex-M4F board qemu-system-arm emulates (mps2-an386): the vector
 * table; at reset the FPU enabled (CP10, CP11 full access) before any floating-point
 * instruction, .data copied, .bss zeroed, newlib's semihosting handles opened, then main and
 * exit (which ends the emulation). */
#include <stdlib.h>

void _init(void) {}
void _fini(void) {}

extern unsigned int __stack, __data_load, __data_start__, __data_end__, __bss_start__,
    __bss_end__;
extern void initialise_monitor_handles(void);
int main(int argc, char** argv);

/* the replay's files on the host (semihosting): the trace in, the board's outputs out */
static char fdc_arg0[] = "replay", fdc_arg1[] = "trace.csv", fdc_arg2[] = "outputs-m4.csv";
static char* fdc_argv[] = {fdc_arg0, fdc_arg1, fdc_arg2, 0};

void fdc_reset_handler(void) {
  unsigned int *src = &__data_load, *dst = &__data_start__;
  *(volatile unsigned int*)0xE000ED88u |= 0xFu << 20; /* CPACR: CP10, CP11 */
  __asm volatile("dsb\n\tisb");
  while (dst < &__data_end__) *dst++ = *src++;
  for (dst = &__bss_start__; dst < &__bss_end__;) *dst++ = 0;
  initialise_monitor_handles();
  exit(main(3, fdc_argv));
}

static void fdc_fault(void) {
  exit(3);
}

__attribute__((section(".vectors"), used)) static void (*const fdc_vectors[16])(void) = {
    (void (*)(void))&__stack, fdc_reset_handler, fdc_fault, fdc_fault, fdc_fault, fdc_fault,
    fdc_fault, 0, 0, 0, 0, fdc_fault, fdc_fault, 0, fdc_fault, fdc_fault};
