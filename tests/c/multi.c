/* multi.c -- several generated packages, and two instances of one law, in one executable.
 *
 * The test writes pkgs.h: for each package it defines PKG, PKGU, PKG_H and PKG_Q0 and
 * includes multi_pkg.inc (which defines static helpers named <prefix>_t*), then defines
 * `static const ops_t packages[]` and NPKG.  Build:
 *   cc -std=c99 -Wall -Wextra -Werror -pedantic -I<build dir> -I<each package> -Itests/c \
 *      tests/c/multi.c -L... -lplanar2_wall -lur5_table ... -lm
 *
 * For every package, two VSC controllers (instances 0 and 1, different initial states)
 * each close the loop with the package's plant (semi-implicit Euler) for NSTEP periods,
 * first each alone, then all instances of all packages stepped interleaved, with a
 * <p>_simulate run of every package in between.  The digests (FNV-1a of every output's
 * bytes) must agree exactly; every call must return OK.  Exit code 0 on success.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define HCAT_(a, b) a##b
#define HCAT(a, b) HCAT_(a, b)
#define F(name) HCAT(PKG, _##name)
#define K(name) HCAT(PKGU, _##name)

#define NSTEP 300
#define NSIM 200

typedef struct {
  const char* name;
  size_t size;
  int (*init)(void* ctx, int instance);
  int (*step)(void* ctx, int k);
  uint64_t (*digest)(const void* ctx);
  int (*simulate)(uint64_t* digest);
} ops_t;

static uint64_t fnv(uint64_t h, const void* p, size_t n) {
  const unsigned char* c = (const unsigned char*)p;
  size_t i;
  for (i = 0; i < n; ++i) { h ^= c[i]; h *= 0x100000001B3ULL; }
  return h;
}
#define FNV0 0xCBF29CE484222325ULL

#include "pkgs.h"

int main(void) {
  enum { NINST = 2 };
  uint64_t alone[NPKG][NINST], inter[NPKG][NINST], sim_alone[NPKG], sim_inter[NPKG];
  void* ctx[NPKG][NINST];
  int i, j, k, st, bad = 0, nsim = 0;
  /* each instance alone, then each simulation alone */
  for (i = 0; i < NPKG; ++i)
    for (j = 0; j < NINST; ++j) {
      void* c = calloc(1, packages[i].size);
      if (!c) return 2;
      st = packages[i].init(c, j);
      for (k = 0; !st && k < NSTEP; ++k) st = packages[i].step(c, k);
      if (st) { printf("%s instance %d alone: status %d\n", packages[i].name, j, st); bad = 1; }
      alone[i][j] = packages[i].digest(c);
      free(c);
    }
  for (i = 0; i < NPKG; ++i)
    if ((st = packages[i].simulate(&sim_alone[i])) != 0) { printf("%s simulate: status %d\n", packages[i].name, st); bad = 1; }
  /* everything interleaved: step k of every instance of every package, a simulation in between */
  for (i = 0; i < NPKG; ++i)
    for (j = 0; j < NINST; ++j) {
      ctx[i][j] = calloc(1, packages[i].size);
      if (!ctx[i][j] || packages[i].init(ctx[i][j], j)) return 2;
    }
  for (k = 0; k < NSTEP; ++k) {
    for (i = 0; i < NPKG; ++i)
      for (j = NINST - 1; j >= 0; --j)   /* reverse instance order, to differ from the runs alone */
        if ((st = packages[i].step(ctx[i][j], k)) != 0 && !bad) {
          printf("%s instance %d interleaved: status %d at step %d\n", packages[i].name, j, st, k);
          bad = 1;
        }
    if (k % 37 == 5 && nsim < NPKG) {   /* simulations in reverse package order, between steps */
      if (packages[NPKG - 1 - nsim].simulate(&sim_inter[NPKG - 1 - nsim])) bad = 1;
      ++nsim;
    }
  }
  for (; nsim < NPKG; ++nsim)
    if (packages[NPKG - 1 - nsim].simulate(&sim_inter[NPKG - 1 - nsim])) bad = 1;
  for (i = 0; i < NPKG; ++i) {
    for (j = 0; j < NINST; ++j) {
      inter[i][j] = packages[i].digest(ctx[i][j]);
      printf("%s instance %d alone %016llx interleaved %016llx%s\n", packages[i].name, j,
             (unsigned long long)alone[i][j], (unsigned long long)inter[i][j],
             alone[i][j] == inter[i][j] ? "" : "  MISMATCH");
      if (alone[i][j] != inter[i][j]) bad = 1;
      free(ctx[i][j]);
    }
    if (alone[i][0] == alone[i][1]) { printf("%s: the two instances did not differ\n", packages[i].name); bad = 1; }
    printf("%s simulate alone %016llx interleaved %016llx%s\n", packages[i].name, (unsigned long long)sim_alone[i],
           (unsigned long long)sim_inter[i], sim_alone[i] == sim_inter[i] ? "" : "  MISMATCH");
    if (sim_alone[i] != sim_inter[i]) bad = 1;
  }
  printf("%s\n", bad ? "FAILED" : "all equal");
  return bad;
}
