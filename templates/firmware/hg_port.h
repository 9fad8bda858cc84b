/* hg_port.h -- the few services the firmware loop needs from its platform.
 *
 * Target (startup.c): output through ARM semihosting, exit through SYS_EXIT, a painted stack.
 * Host (-DHG_HOST, the reference run of the same loop): stdio, and no stack measurement.
 */
#ifndef HG_PORT_H
#define HG_PORT_H

#include <stdint.h>

#define HG_STACK_PATTERN 0x5AA5C33C /* no suffix: also used in inline assembly */
#define HG_STR_(x) #x
#define HG_STR(x) HG_STR_(x)

void hg_write(const char* text);  /* write a NUL-terminated string */
void hg_exit(int code);           /* end the program (0 = success) */
void hg_stack_paint(void);        /* paint the stack below the caller's sp */
uintptr_t hg_stack_lowest(void);  /* lowest stack word that lost its paint */
uintptr_t hg_stack_top(void);     /* initial stack pointer */

#endif
