/* main.c -- a starting point for running a hybridgen controller on a real Cortex-M board.
 *
 * The controller of package "panda_plane" (replace the prefix panda_plane_ / PANDA_PLANE_ by
 * your package's) runs in the period interrupt: SysTick at CONTROL_HZ.  Each period:
 * read the sensors, one <p>_law_step, write the actuators.  Everything is static; nothing
 * is allocated.  The four board_* functions are yours (weak stubs here, so this file
 * compiles and links as it is): they talk to your encoders, force sensor and drives.
 *
 * Build (Cortex-M7 with a double-precision FPU, e.g. STM32H7 or i.MX RT1060):
 *   arm-none-eabi-gcc -mcpu=cortex-m7 -mfpu=fpv5-d16 -mfloat-abi=hard -mthumb -std=c99 -O2 \
 *     -ffunction-sections -fdata-sections -I<package> -c main.c
 * and link it with the package's two sources, your vendor's startup file and linker script
 * (or hybridgen's: templates/firmware/startup.c, link.ld), -Wl,--gc-sections -lm.
 * For a Cortex-M4F (single-precision FPU) generate the package with --real float and use
 * -mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard.  See README.md next to this file.
 */
#include <stdint.h>
#include <string.h>

#include "panda_plane.h"

#define CONTROL_HZ 1000u            /* the package was generated for period 1 ms (spec.json "period") */
#define CPU_HZ 600000000u           /* core clock after your clock setup (SystemCoreClock) */
#define LAW PANDA_PLANE_LAW_VSC

typedef panda_plane_real real;

/* ---- board hooks: replace these (weak: a board file may define them) ---------------------------- */
__attribute__((weak)) void board_init(void) {}                       /* clocks, GPIO, encoders, drives */
__attribute__((weak)) void board_read(real* q, real* qdot, real* lam) { /* joint angles [rad], rates, force [N] */
  (void)q; (void)qdot; (void)lam;
}
__attribute__((weak)) void board_write(const real* u) { (void)u; }     /* joint torques [N m] to the drives */
__attribute__((weak)) void board_fault(int status) { (void)status; }  /* e.g. disable the drives, brake */

/* ---- Cortex-M core registers (CMSIS names) -------------------------------------------------------- */
#define SYST_CSR (*(volatile uint32_t*)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t*)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t*)0xE000E018u)
#define DEMCR (*(volatile uint32_t*)0xE000EDFCu)
#define DWT_CTRL (*(volatile uint32_t*)0xE0001000u)
#define DWT_CYCCNT (*(volatile uint32_t*)0xE0001004u)
#define CPACR (*(volatile uint32_t*)0xE000ED88u)

static panda_plane_params params;
static panda_plane_state state;
static panda_plane_ref ref;
static real q[PANDA_PLANE_NQ], qdot[PANDA_PLANE_NQ], lam[PANDA_PLANE_NLAM], u[PANDA_PLANE_NQ];
static volatile uint32_t ticks, overruns, cycles_last, cycles_max;
static volatile int status_last, busy;

/* The period interrupt: one control step.  Its priority must be above anything that could
 * delay it; an overrun (the previous step still running) is counted, never nested. */
void SysTick_Handler(void) {
  uint32_t c0;
  int st;
  if (busy) { overruns++; return; }
  busy = 1;
  c0 = DWT_CYCCNT;
  board_read(q, qdot, lam);
  st = panda_plane_references((real)ticks / (real)CONTROL_HZ, &ref);  /* or your planner's ref */
  if (st == PANDA_PLANE_OK) st = panda_plane_law_step(&params, &state, q, qdot, lam, &ref,
                                                      (real)1 / (real)CONTROL_HZ, u, 0);
  /* OK: u is the law's; CONTACT_LOST: u is the safe output (gravity + damping), still written */
  if (st == PANDA_PLANE_OK || st == PANDA_PLANE_CONTACT_LOST) board_write(u);
  else board_fault(st);                        /* any other status: outputs untouched */
  status_last = st;
  cycles_last = DWT_CYCCNT - c0;               /* the cost of this period, in core cycles */
  if (cycles_last > cycles_max) cycles_max = cycles_last;
  ticks++;
  busy = 0;
}

int main(void) {
  CPACR |= 0xFu << 20;                         /* FPU on (if your startup file does not) */
  __asm__ volatile("dsb\n isb" ::: "memory");
  DEMCR |= 1u << 24;                           /* trace enable, then the cycle counter */
  DWT_CYCCNT = 0;
  DWT_CTRL |= 1u;
  board_init();
  panda_plane_default_params(&params);         /* or panda_plane_set_params after your own gains */
  board_read(q, qdot, lam);
  if (panda_plane_law_reset(LAW, &params, &state, q, qdot, lam, 0) != PANDA_PLANE_OK) {
    board_fault(-1);
    for (;;) {
    }
  }
  SYST_RVR = CPU_HZ / CONTROL_HZ - 1u;         /* SysTick from the core clock */
  SYST_CVR = 0;
  SYST_CSR = 7u;                               /* enable, interrupt, processor clock */
  for (;;) __asm__ volatile("wfi");            /* everything happens in the interrupt */
}
