/* replay.c -- replay a fixed input set through one generated package; print every output.
 *
 * Build (host, or arm-linux-gnueabihf-gcc to run under qemu-arm):
 *   cc -std=c99 -DPKG=planar2_wall -DPKGU=PLANAR2_WALL -DPKG_H='"planar2_wall.h"' -I<pkg> \
 *      tests/c/replay.c <pkg>/planar2_wall.c <pkg>/planar2_wall_kernels.c -lm
 *
 * replay rec FILE   FILE = N, then N records of
 *                   t q[NQ] qdot[NQ] lam[NLAM] z1d[NZ] z1d_dot[NZ] z1d_ddot[NZ] lamd[NLAM] lamd_dot[NLAM] dt
 *                   For each record: references(t), coordinates, ctc, every law's law_step (each
 *                   law keeps its state across records; law_reset at record 0 with sigma0 = 0.5,
 *                   so that the switching functions start off the surface) and plant(u_ctc).
 * replay sim FILE   FILE = law steps dt substeps q0[NQ] qdot0[NQ] sigma0_flag sigma0[NSIGMA]
 *                   followed by the plant struct: its real fields in declaration order, then
 *                   its integer fields (the seed), as the header's X-macros list them.
 *                   Runs <p>_simulate, prints one row per completed step, then "simend 0 STATUS DONE".
 *
 * Input numbers are read as double and rounded to the package's real type; outputs are
 * printed as "<tag> <k> <status> v..." with %.17g.  The exit code is 0 unless the input
 * cannot be read.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "pkg.h"

static FILE* in;

static int rd(real* dst, int n) {
  int i;
  for (i = 0; i < n; ++i) {
    double v;
    if (fscanf(in, "%lf", &v) != 1) return 0;
    dst[i] = (real)v;
  }
  return 1;
}

static void pr(const real* v, int n) {
  int i;
  for (i = 0; i < n; ++i) printf(" %.17g", (double)v[i]);
}

static int records(void) {
  int n, k, law;
  params_t p;
  plant_t pp;
  state_t s[NLAWS];
  real sigma0[NSIGMA];
  if (fscanf(in, "%d", &n) != 1 || n <= 0) return 2;
  F(default_params)(&p);
  F(default_plant)(&pp);
  for (k = 0; k < NSIGMA; ++k) sigma0[k] = (real)0.5;
  memset(s, 0, sizeof s);
  for (k = 0; k < n; ++k) {
    real t, q[NQ], qdot[NQ], lam[NLAM], dt, u[NQ], u_ctc[NQ], sig[NSIGMA], z1[NZ], z1_dot[NZ], Fc[NLAM];
    real qddot[NQ], lp[NLAM];
    ref_t ref, r2;
    int st;
    if (!rd(&t, 1) || !rd(q, NQ) || !rd(qdot, NQ) || !rd(lam, NLAM) || !rd(ref.z1d, NZ) || !rd(ref.z1d_dot, NZ) ||
        !rd(ref.z1d_ddot, NZ) || !rd(ref.lamd, NLAM) || !rd(ref.lamd_dot, NLAM) || !rd(&dt, 1))
      return 3;
    memset(&r2, 0, sizeof r2);
    st = F(references)(t, &r2);
    printf("ref %d %d", k, st);
    pr(r2.z1d, NZ); pr(r2.z1d_dot, NZ); pr(r2.z1d_ddot, NZ); pr(r2.lamd, NLAM); pr(r2.lamd_dot, NLAM);
    printf("\n");
    memset(z1, 0, sizeof z1); memset(z1_dot, 0, sizeof z1_dot); memset(Fc, 0, sizeof Fc);
    st = F(coordinates)(q, qdot, z1, z1_dot, Fc);
    printf("coord %d %d", k, st); pr(z1, NZ); pr(z1_dot, NZ); pr(Fc, NLAM); printf("\n");
    memset(u_ctc, 0, sizeof u_ctc);
    st = F(ctc)(&p, q, qdot, &ref, u_ctc);
    printf("ctc %d %d", k, st); pr(u_ctc, NQ); printf("\n");
    for (law = 0; law < NLAWS; ++law) {
      if (k == 0) {
        st = F(law_reset)(law, &p, &s[law], q, qdot, lam, sigma0);
        printf("reset%d %d %d", law, k, st); pr(s[law].x, NXMAX); printf("\n");
      }
      memset(u, 0, sizeof u); memset(sig, 0, sizeof sig);
      st = F(law_step)(&p, &s[law], q, qdot, lam, &ref, dt, u, sig);
      printf("law%d %d %d", law, k, st); pr(u, NQ); pr(sig, NSIGMA); pr(s[law].x, NXMAX); printf("\n");
    }
    memset(qddot, 0, sizeof qddot); memset(lp, 0, sizeof lp);
    st = F(plant)(&pp, q, qdot, u_ctc, qddot, lp);
    printf("plant %d %d", k, st); pr(qddot, NQ); pr(lp, NLAM); printf("\n");
  }
  return 0;
}

static int simulation(void) {
  int law, steps, substeps, flag, st, done = -1, k, ok;
  double seed;
  real dt, q0[NQ], qdot0[NQ], sigma0[NSIGMA];
  params_t p;
  plant_t pp;
  log_t log;
  real *buf, *t, *z1, *z1d, *lam, *lamd, *u, *qq;
  int* status;
  if (fscanf(in, "%d %d", &law, &steps) != 2 || steps <= 0 || steps > 1000000) return 2;
  if (!rd(&dt, 1) || fscanf(in, "%d", &substeps) != 1 || !rd(q0, NQ) || !rd(qdot0, NQ) ||
      fscanf(in, "%d", &flag) != 1 || !rd(sigma0, NSIGMA))
    return 3;
  F(default_params)(&p);
  F(default_plant)(&pp);
  ok = 1;
#define READ_REAL(name, n) ok = ok && rd(pp.name, n);
#define READ_ULONG(name) ok = ok && fscanf(in, "%lf", &seed) == 1 && ((pp.name = (unsigned long)seed), 1);
  K(PLANT_REAL_FIELDS)(READ_REAL)
  K(PLANT_ULONG_FIELDS)(READ_ULONG)
  if (!ok) return 4;
  buf = (real*)calloc((size_t)steps * (1 + 2 * NZ + 2 * NLAM + 2 * NQ), sizeof(real));
  status = (int*)calloc((size_t)steps, sizeof(int));
  if (!buf || !status) return 5;
  t = buf; z1 = t + steps; z1d = z1 + steps * NZ; lam = z1d + steps * NZ; lamd = lam + steps * NLAM;
  u = lamd + steps * NLAM; qq = u + steps * NQ;
  memset(&log, 0, sizeof log);
  log.t = t; log.z1 = z1; log.z1d = z1d; log.lam = lam; log.lamd = lamd; log.u = u; log.q = qq;
  log.status = status;
  st = F(simulate)(law, &p, &pp, q0, qdot0, flag ? sigma0 : 0, dt, substeps, steps, &log, &done);
  for (k = 0; k < done; ++k) {
    printf("sim %d %d", k, status[k]);
    pr(t + k, 1); pr(z1 + k * NZ, NZ); pr(z1d + k * NZ, NZ); pr(lam + k * NLAM, NLAM); pr(lamd + k * NLAM, NLAM);
    pr(u + k * NQ, NQ); pr(qq + k * NQ, NQ);
    printf("\n");
  }
  printf("simend 0 %d %d\n", st, done);
  free(buf);
  free(status);
  return 0;
}

int main(int argc, char** argv) {
  int rc;
  if (argc != 3 || (strcmp(argv[1], "rec") && strcmp(argv[1], "sim"))) {
    fprintf(stderr, "usage: %s rec|sim FILE\n", argv[0]);
    return 2;
  }
  in = fopen(argv[2], "r");
  if (!in) { perror(argv[2]); return 2; }
  rc = strcmp(argv[1], "rec") == 0 ? records() : simulation();
  fclose(in);
  if (rc) fprintf(stderr, "%s: bad input (code %d)\n", argv[2], rc);
  return rc;
}
