/* startup.c -- reset, vector table, FPU, painted stack and semihosting for a bare-metal
 * Cortex-M image (hybridgen firmware; see examples/firmware/README.md for real boards).
 *
 * Reset_Handler: enables the FPU (CPACR CP10/CP11 full access), copies .data from flash,
 * zeroes .bss, paints the stack below the current stack pointer with HG_STACK_PATTERN,
 * calls main() and ends the program with its return value (semihosting SYS_EXIT).
 * No heap: nothing here or in the package calls malloc, and no _sbrk is provided, so a
 * libc function that needed one would fail to link.
 *
 * Symbols from the linker script: __stack_bottom, __stack_top, __data_load, __data_start,
 * __data_end, __bss_start, __bss_end.
 */
#include <stdint.h>

#include "hg_port.h"

extern uint32_t __stack_top[], __stack_bottom[], __data_load[], __data_start[], __data_end[], __bss_start[],
    __bss_end[];
int main(void);

/* ARM semihosting: operation in r0, argument in r1, "bkpt 0xab" on M-profile cores. */
static int semihost(int op, const void* arg) {
  register int r0 __asm__("r0") = op;
  register const void* r1 __asm__("r1") = arg;
  __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
  return r0;
}

void hg_write(const char* text) { semihost(0x04, text); } /* SYS_WRITE0 */

void hg_exit(int code) {
  /* SYS_EXIT: ADP_Stopped_ApplicationExit (exit status 0) or ADP_Stopped_RunTimeErrorUnknown (1) */
  semihost(0x18, (const void*)(uintptr_t)(code == 0 ? 0x20026u : 0x20023u));
  for (;;) {
  }
}

/* Paint every word from __stack_bottom up to the caller's stack pointer.  Naked, so that it
 * uses no stack itself: the caller's sp is the first word not painted. */
__attribute__((naked, noinline)) void hg_stack_paint(void) {
  __asm__ volatile(
      "movw r0, #:lower16:__stack_bottom\n"
      "movt r0, #:upper16:__stack_bottom\n"
      "mov r1, sp\n"
      "movw r2, #:lower16:" HG_STR(HG_STACK_PATTERN) "\n"
      "movt r2, #:upper16:" HG_STR(HG_STACK_PATTERN) "\n"
      "1: cmp r0, r1\n"
      "bhs 2f\n"
      "str r2, [r0], #4\n"
      "b 1b\n"
      "2: bx lr\n");
}

/* Address of the lowest stack word that no longer holds the paint (scanning up from
 * __stack_bottom; __stack_top if all of it does).  Naked: uses no stack. */
__attribute__((naked, noinline)) uintptr_t hg_stack_lowest(void) {
  __asm__ volatile(
      "movw r0, #:lower16:__stack_bottom\n"
      "movt r0, #:upper16:__stack_bottom\n"
      "movw r1, #:lower16:__stack_top\n"
      "movt r1, #:upper16:__stack_top\n"
      "movw r2, #:lower16:" HG_STR(HG_STACK_PATTERN) "\n"
      "movt r2, #:upper16:" HG_STR(HG_STACK_PATTERN) "\n"
      "1: cmp r0, r1\n"
      "bhs 2f\n"
      "ldr r3, [r0]\n"
      "cmp r3, r2\n"
      "bne 2f\n"
      "adds r0, r0, #4\n"
      "b 1b\n"
      "2: bx lr\n");
}

uintptr_t hg_stack_top(void) { return (uintptr_t)__stack_top; }

void Reset_Handler(void) {
  uint32_t *src, *dst;
  /* FPU: CPACR (0xE000ED88) CP10 and CP11 full access, before any floating-point instruction */
  *(volatile uint32_t*)0xE000ED88u |= 0xFu << 20;
  __asm__ volatile("dsb\n isb" ::: "memory");
  for (src = __data_load, dst = __data_start; dst < __data_end;) *dst++ = *src++;
  for (dst = __bss_start; dst < __bss_end;) *dst++ = 0;
  hg_stack_paint();
  hg_exit(main());
}

static void fault(const char* what) {
  hg_write(what);
  hg_exit(1);
}
void HardFault_Handler(void) { fault("fault: HardFault\n"); }
void MemManage_Handler(void) { fault("fault: MemManage\n"); }
void BusFault_Handler(void) { fault("fault: BusFault\n"); }
void UsageFault_Handler(void) { fault("fault: UsageFault\n"); }
void Default_Handler(void) { fault("fault: unexpected exception\n"); }

/* Handlers an application may define (weak: Default_Handler until it does), CMSIS names. */
void SVC_Handler(void) __attribute__((weak, alias("Default_Handler")));
void DebugMon_Handler(void) __attribute__((weak, alias("Default_Handler")));
void PendSV_Handler(void) __attribute__((weak, alias("Default_Handler")));
void SysTick_Handler(void) __attribute__((weak, alias("Default_Handler")));

/* ARMv7-M vector table: initial stack pointer, then the system exceptions (no device
 * interrupt is used: the loop of main.c is the period; examples/firmware/main.c runs the
 * law in SysTick_Handler instead).  A real part appends its device IRQ vectors. */
__attribute__((section(".isr_vector"), used)) void (*const hg_vectors[16])(void) = {
    (void (*)(void))__stack_top, Reset_Handler, Default_Handler, HardFault_Handler, MemManage_Handler,
    BusFault_Handler, UsageFault_Handler, 0, 0, 0, 0, SVC_Handler, DebugMon_Handler, 0, PendSV_Handler,
    SysTick_Handler,
};
