/* fuzz.c -- random and adversarial inputs through every public function of one package.
 *
 * Build with sanitizers, e.g.
 *   cc -std=c99 -O1 -g -fsanitize=address,undefined -fno-sanitize-recover=all \
 *      -DPKG=planar2_wall -DPKGU=PLANAR2_WALL -DPKG_H='"planar2_wall.h"' -I<pkg> -Itests/c \
 *      tests/c/fuzz.c <pkg>/planar2_wall.c <pkg>/planar2_wall_kernels.c -lm
 * Usage: fuzz ITERATIONS SEED q0[NQ]
 *
 * Inputs mix near-nominal values (around q0, the task's references, the default gains)
 * with adversarial ones: +-huge (1e300, or 1e38 for float), denormals, NaN, +-Inf, +-0,
 * negative gains, dt = 0 / -1 / NaN, bad law ids, bad step counts and NULL pointers.
 * Checked for every call:
 *   - the status is one of the documented codes (0 .. ERR_SIZE);
 *   - on error every output (u, sigma, state, z1..., qddot, lam, ref) is byte-for-byte untouched
 *     (outputs are pre-filled with a sentinel); for simulate, *done counts completed rows;
 *   - on success every output is finite.
 * Crashes and undefined behaviour are caught by the sanitizers.  Prints a histogram of
 * statuses per function; exits 1 on the first few contract violations.
 */
#include <float.h>
#include <limits.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "pkg.h"

#define SENT 0xA5

enum { FN_REFS, FN_COORDS, FN_CTC, FN_RESET, FN_STEP, FN_PLANT, FN_SIM, FN_CHECK, FN_SET, FN_STRINGS, NFN };
static const char* fn_names[NFN] = {"references", "coordinates", "ctc", "law_reset", "law_step",
                                    "plant", "simulate", "check_params", "set_params", "status_string/info"};
static long hist[NFN][NSTATUS + 1];
static long violations;
static uint64_t rng_s;
static real q0[NQ];

static uint64_t next(void) { /* xorshift64* */
  rng_s ^= rng_s >> 12; rng_s ^= rng_s << 25; rng_s ^= rng_s >> 27;
  return rng_s * 0x2545F4914F6CDD1DULL;
}
static double unif(void) { return (double)(next() >> 11) * (1.0 / 9007199254740992.0); }
static int pick(int n) { return (int)(unif() * n); }
static int chance(double p) { return unif() < p; }

static real adversarial(void) {
  const int is_float = sizeof(real) == sizeof(float);
  switch (pick(14)) {
    case 0: return (real)0.0;
    case 1: return (real)-0.0;
    case 2: return (real)(is_float ? 1e38 : 1e300);
    case 3: return (real)(is_float ? -1e38 : -1e300);
    case 4: return (real)(is_float ? 1e-40 : 1e-310);          /* denormal */
    case 5: return (real)(is_float ? -1e-45 : -4.9e-324);      /* smallest denormal */
    case 6: return (real)NAN;
    case 7: return (real)INFINITY;
    case 8: return (real)-INFINITY;
    case 9: return (real)(is_float ? 1e19 : 1e154);            /* squares overflow */
    case 10: return (real)(is_float ? FLT_MAX : DBL_MAX);
    case 11: return (real)(is_float ? FLT_MIN : DBL_MIN);
    case 12: return (real)-1.0;
    default: return (real)((unif() - 0.5) * pow(10.0, 12.0 * unif() - 6.0));
  }
}

/* Fill v[n]: nominal (base + noise), or with one adversarial element, or all random/adversarial. */
static void fill(real* v, int n, const real* base, double noise) {
  int i, mode = pick(10);
  for (i = 0; i < n; ++i) v[i] = (real)((base ? (double)base[i] : 0.0) + noise * (2 * unif() - 1));
  if (n == 0) return;
  if (mode < 5) return;
  if (mode < 8) { v[pick(n)] = adversarial(); return; }
  for (i = 0; i < n; ++i) v[i] = mode == 8 ? adversarial() : (real)((unif() - 0.5) * pow(10.0, 8.0 * unif() - 4.0));
}

static real pick_dt(void) {
  switch (pick(10)) {
    case 0: return (real)0.0;
    case 1: return (real)-1.0;
    case 2: return (real)-0.0;
    case 3: return adversarial();
    case 4: return (real)(unif() * 0.1);
    default: return (real)1e-3;
  }
}

static int pick_law(void) {
  switch (pick(20)) {
    case 0: return -1;
    case 1: return NLAWS;
    case 2: return INT_MAX;
    case 3: return INT_MIN;
    default: return pick(NLAWS);
  }
}

static int finite_all(const real* v, int n) {
  int i;
  for (i = 0; i < n; ++i) if (!isfinite(v[i])) return 0;
  return 1;
}

static int untouched(const void* p, size_t n) {
  const unsigned char* c = (const unsigned char*)p;
  size_t i;
  for (i = 0; i < n; ++i) if (c[i] != SENT) return 0;
  return 1;
}

static void fail(long it, int fn, int st, const char* what) {
  if (violations < 20) fprintf(stderr, "iteration %ld: %s returned %d: %s\n", it, fn_names[fn], st, what);
  ++violations;
}

static int record(long it, int fn, int st) {
  if (st < 0 || st >= NSTATUS) { fail(it, fn, st, "status outside the documented set"); hist[fn][NSTATUS]++; return 0; }
  hist[fn][st]++;
  return 1;
}

/* Gains: the validated defaults, or edited ones -- validated again with set_params (which leaves
 * the struct untouched when they are invalid), or not (a valid edit must then be refused with
 * ERR_PARAM), or with a corrupted validated copy or tag. */
static void gen_params(params_t* p) {
  real* a = (real*)p;
  int n = (int)(offsetof(params_t, validated) / sizeof(real));   /* the gains precede the copy */
  F(default_params)(p);
  /* the wrapper's stages (force filter, contact supervision, saturation, friction compensation)
   * switched on with valid values, so that their code paths are fuzzed as well */
  if (chance(0.4)) {
    int i;
    for (i = 0; i < NLAM; ++i) {
      p->lam_cutoff[i] = chance(0.7) ? (real)(unif() * 100) : 0;
      p->lost_ratio[i] = chance(0.6) ? (real)unif() : 0;
      p->lost_residual[i] = chance(0.3) ? (real)(unif() * 0.01) : 0;
    }
    p->lost_window[0] = (real)(unif() * 0.02);
    for (i = 0; i < NQ; ++i) p->u_max[i] = chance(0.7) ? (real)(unif() * 50) : 0;
    p->mu_hat[0] = chance(0.5) ? (real)unif() : 0;
    (void)F(set_params)(p);
  }
  if (chance(0.5)) return;
  switch (pick(4)) {
    case 0: fill(a, n, 0, 0); break;
    case 1: a[pick(n)] = chance(0.5) ? adversarial() : (real)-(real)unif() * 10; break;   /* negative gain */
    case 2: a[pick(n)] *= (real)(1.0 + unif()); break;                            /* a valid edit */
    default: if (chance(0.5)) p->validated_tag ^= (uint64_t)1 << pick(64); else p->validated[pick(n)] = adversarial(); break;
  }
  if (chance(0.5)) (void)F(set_params)(p);
}

static void gen_plant(plant_t* pp) {
  real* a = (real*)pp;
  int n = (int)(offsetof(plant_t, sensor_average) / sizeof(real)); /* the reals precede the integers */
  F(default_plant)(pp);
  pp->seed = (unsigned long)next();
  if (chance(0.3)) pp->lam_noise[0] = (real)(unif() * 0.5);
  if (chance(0.3)) { pp->sensor_average = (unsigned long)pick(3); pp->sensor_delay = (unsigned long)pick(20); }
  if (chance(0.2)) { pp->surface_move[0] = (real)(unif() * 0.01); pp->surface_move_time[0] = (real)(unif() * 0.004); }
  if (chance(0.2)) { pp->contact_stiffness[0] = (real)(1e3 + unif() * 1e5); pp->contact_damping[0] = (real)(unif() * 1e3); }
  if (chance(0.5)) return;
  if (chance(0.2)) { fill(a, n, 0, 0); return; }
  a[pick(n)] = chance(0.5) ? adversarial() : (real)-(real)unif();
}

static void gen_ref(ref_t* r) {
  real t = (real)(unif() * 10);
  if (chance(0.1)) t = adversarial();
  if (F(references)(t, r) != K(OK)) memset(r, 0, sizeof *r);
  if (chance(0.4)) {
    real* a = (real*)r;
    int n = (int)(sizeof *r / sizeof(real));
    if (chance(0.7)) a[pick(n)] = adversarial(); else fill(a, n, 0, 0);
  }
}

static void gen_state(real* q, real* qdot, real* lam) {
  static const real zero[NQ];
  real l10[NLAM];
  int i;
  for (i = 0; i < NLAM; ++i) l10[i] = 10;
  fill(q, NQ, q0, 0.05);
  fill(qdot, NQ, zero, 0.5);
  fill(lam, NLAM, l10, 2);
}

int main(int argc, char** argv) {
  long iters, it;
  int i, f;
  if (argc != 3 + NQ) { fprintf(stderr, "usage: %s ITERATIONS SEED q0[%d]\n", argv[0], NQ); return 2; }
  iters = atol(argv[1]);
  rng_s = (uint64_t)strtoull(argv[2], 0, 10) * 0x9E3779B97F4A7C15ULL + 1;
  for (i = 0; i < NQ; ++i) q0[i] = (real)atof(argv[3 + i]);

  for (it = 0; it < iters; ++it) {
    params_t p;
    plant_t pp;
    ref_t ref;
    state_t s, s_before;
    real q[NQ], qdot[NQ], lam[NLAM], u[NQ], sig[NSIGMA], sigma0[NSIGMA], dt;
    int st, law;
    f = pick(NFN);
    gen_params(&p);
    gen_ref(&ref);
    gen_state(q, qdot, lam);
    dt = pick_dt();
    law = pick_law();
    memset(u, SENT, sizeof u);
    memset(sig, SENT, sizeof sig);
    switch (f) {
      case FN_REFS: {
        ref_t r;
        real t = chance(0.5) ? (real)(unif() * 20 - 5) : adversarial();
        memset(&r, SENT, sizeof r);
        st = F(references)(t, chance(0.02) ? 0 : &r);
        if (!record(it, f, st)) break;
        if (st && !untouched(&r, sizeof r)) fail(it, f, st, "ref written on error");
        if (!st && !finite_all((real*)&r, (int)(sizeof r / sizeof(real)))) fail(it, f, st, "non-finite ref");
        break;
      }
      case FN_COORDS: {
        real z1[NZ], z1d[NZ], Fc[NLAM];
        memset(z1, SENT, sizeof z1); memset(z1d, SENT, sizeof z1d); memset(Fc, SENT, sizeof Fc);
        st = F(coordinates)(chance(0.03) ? 0 : q, chance(0.03) ? 0 : qdot, chance(0.1) ? 0 : z1,
                            chance(0.1) ? 0 : z1d, chance(0.1) ? 0 : Fc);
        if (!record(it, f, st)) break;
        if (st && !(untouched(z1, sizeof z1) && untouched(z1d, sizeof z1d) && untouched(Fc, sizeof Fc)))
          fail(it, f, st, "outputs written on error");
        break;
      }
      case FN_CTC:
        st = F(ctc)(chance(0.03) ? 0 : &p, chance(0.03) ? 0 : q, chance(0.03) ? 0 : qdot, chance(0.03) ? 0 : &ref,
                    chance(0.03) ? 0 : u);
        if (!record(it, f, st)) break;
        if (st == K(CONTACT_LOST)) {   /* the residual supervision: the safe output is written */
          if (!finite_all(u, NQ)) fail(it, f, st, "contact lost: non-finite safe output");
          break;
        }
        if (st && !untouched(u, sizeof u)) fail(it, f, st, "u written on error");
        if (!st && !finite_all(u, NQ)) fail(it, f, st, "non-finite u");
        break;
      case FN_RESET:
        memset(&s, SENT, sizeof s);
        fill(sigma0, NSIGMA, 0, 0.5);
        st = F(law_reset)(law, chance(0.03) ? 0 : &p, chance(0.03) ? 0 : &s, chance(0.03) ? 0 : q,
                          chance(0.03) ? 0 : qdot, chance(0.05) ? 0 : lam, chance(0.4) ? 0 : sigma0);
        if (!record(it, f, st)) break;
        if (st && !untouched(&s, sizeof s)) fail(it, f, st, "state written on error");
        if (!st && !finite_all(s.x, NXMAX)) fail(it, f, st, "non-finite state");
        break;
      case FN_STEP: {
        params_t p0;
        real q1[NQ], qd1[NQ], l1[NLAM];
        /* a valid state from a nominal reset, then an adversarial step */
        F(default_params)(&p0);
        gen_state(q1, qd1, l1);
        memset(&s, 0, sizeof s);
        if (F(law_reset)(law < 0 || law >= NLAWS ? 0 : law, &p0, &s, q1, qd1, l1, 0) != K(OK)) {
          memset(&s, 0, sizeof s);
          s.law = law < 0 || law >= NLAWS ? 0 : law;
        }
        if (chance(0.1)) s.law = law;
        if (chance(0.1)) s.x[pick(NXMAX)] = adversarial();
        if (chance(0.05)) s.lam_f[pick(NLAM)] = adversarial();
        if (chance(0.05)) s.lost_time = adversarial();
        if (chance(0.2)) s.flags = pick(8);
        memcpy(&s_before, &s, sizeof s);
        st = F(law_step)(chance(0.03) ? 0 : &p, chance(0.03) ? 0 : &s, chance(0.03) ? 0 : q, chance(0.03) ? 0 : qdot,
                         chance(0.03) ? 0 : lam, chance(0.03) ? 0 : &ref, dt, chance(0.03) ? 0 : u,
                         chance(0.2) ? 0 : sig);
        if (!record(it, f, st)) break;
        if (st == K(CONTACT_LOST)) {
          /* the one status that writes an output: the safe torque; sigma and the law state are kept */
          if (!finite_all(u, NQ) || !untouched(sig, sizeof sig) || memcmp(s.x, s_before.x, sizeof s.x))
            fail(it, f, st, "contact lost: non-finite safe output, or sigma or law state written");
          if (!(s.flags & K(FLAG_CONTACT_LOST))) fail(it, f, st, "contact lost but not flagged");
          break;
        }
        if (st && (!untouched(u, sizeof u) || !untouched(sig, sizeof sig) || memcmp(&s, &s_before, sizeof s)))
          fail(it, f, st, "u, sigma or state written on error");
        if (!st && !finite_all(u, NQ)) fail(it, f, st, "non-finite u");
        for (i = 0; !st && i < NQ; ++i)
          if (p.u_max[i] > 0 && fabs(u[i]) > p.u_max[i]) fail(it, f, st, "torque beyond u_max");
        /* slots beyond the law's nx are not part of its state: they must stay as they were */
        for (i = 0; !st && i < NXMAX; ++i)
          if (isfinite(s_before.x[i]) ? !isfinite(s.x[i]) : memcmp(&s.x[i], &s_before.x[i], sizeof(real)))
            fail(it, f, st, "non-finite state");
        break;
      }
      case FN_PLANT: {
        real qddot[NQ], lp[NLAM];
        gen_plant(&pp);
        fill(u, NQ, 0, 20);
        memset(qddot, SENT, sizeof qddot); memset(lp, SENT, sizeof lp);
        st = F(plant)(chance(0.03) ? 0 : &pp, chance(0.03) ? 0 : q, chance(0.03) ? 0 : qdot, chance(0.03) ? 0 : u,
                      chance(0.1) ? 0 : qddot, chance(0.1) ? 0 : lp);
        if (!record(it, f, st)) break;
        if (st && !(untouched(qddot, sizeof qddot) && untouched(lp, sizeof lp))) fail(it, f, st, "outputs written on error");
        break;
      }
      case FN_SIM: {
        enum { MAXS = 6 };
        real lt[MAXS], lq[MAXS * NQ], lu[MAXS * NQ], ll[MAXS * NLAM], lz[MAXS * NZ], ls[MAXS * NSIGMA];
        int lst[MAXS], done = -7, k;
        int steps = chance(0.15) ? pick(3) - 1 : 1 + pick(MAXS), sub = chance(0.15) ? pick(3) - 1 : 1 + pick(3);
        log_t lg, *lgp = chance(0.05) ? 0 : &lg;
        gen_plant(&pp);
        fill(sigma0, NSIGMA, 0, 0.2);
        if (chance(0.5)) { for (i = 0; i < NQ; ++i) q[i] = q0[i]; }
        memset(&lg, 0, sizeof lg);
        lg.t = chance(0.8) ? lt : 0; lg.q = chance(0.8) ? lq : 0; lg.u = lu; lg.lam = ll; lg.z1 = lz;
        lg.sigma = ls; lg.status = chance(0.8) ? lst : 0;
        memset(lt, SENT, sizeof lt); memset(lst, SENT, sizeof lst);
        st = F(simulate)(law, chance(0.03) ? 0 : &p, chance(0.03) ? 0 : &pp, chance(0.03) ? 0 : q,
                         chance(0.03) ? 0 : qdot, chance(0.5) ? 0 : sigma0, dt, sub, steps,
                         lgp, chance(0.05) ? 0 : &done);
        if (!record(it, f, st)) break;
        if (done != -7 && (done < 0 || done > (steps > 0 ? steps : 0))) fail(it, f, st, "done out of range");
        if ((!st || st == K(CONTACT_LOST)) && done != -7 && done != steps) fail(it, f, st, "ok but not all steps done");
        if (done > 0 && lgp && lg.t)
          for (k = 0; k < done; ++k)
            if (!isfinite(lt[k]) || (lg.status && lst[k] != 0 && !(st != K(OK) && lst[k] == K(CONTACT_LOST))))
              fail(it, f, st, "bad log row");
        break;
      }
      case FN_CHECK: {
        params_t before = p;
        st = F(check_params)(chance(0.05) ? 0 : &p);
        record(it, f, st);
        if (memcmp(&before, &p, sizeof p)) fail(it, f, st, "check_params modified the struct");
        break;
      }
      case FN_SET: {
        /* set_params: the struct untouched on error; on success accepted by the stepping functions */
        params_t before = p;
        st = F(set_params)(chance(0.05) ? 0 : &p);
        if (!record(it, f, st)) break;
        if (st && memcmp(&before, &p, sizeof p)) fail(it, f, st, "params written on error");
        if (st != F(check_params)(&p) && !(st == K(ERR_NULL))) fail(it, f, st, "set_params and check_params disagree");
        if (!st && F(ctc)(&p, q, qdot, &ref, u) == K(ERR_PARAM)) fail(it, f, st, "ctc refused validated gains");
        break;
      }
      default: {
        const char* a = F(status_string)((int)(next() % 25) - 5);
        const char* b = F(info)();
        if (!a || !b || !*a || b[0] != '{') fail(it, f, 0, "bad string");
        F(default_params)(0);   /* documented as a no-op */
        F(default_plant)(0);
        record(it, f, 0);
      }
    }
  }
  for (f = 0; f < NFN; ++f) {
    printf("%-20s", fn_names[f]);
    for (i = 0; i <= NSTATUS; ++i) if (hist[f][i]) printf(" %s%d:%ld", i == NSTATUS ? "bad" : "", i, hist[f][i]);
    printf("\n");
  }
  printf("iterations %ld violations %ld\n", iters, violations);
  return violations ? 1 : 0;
}
