/* multi_pkg.inc -- per-package part of multi.c; included once per package by pkgs.h with
 * PKG, PKGU, PKG_H and PKG_Q0 defined.  Defines static <prefix>_t* helpers only. */
#include PKG_H

typedef struct {
  F(params) p;
  F(plant_params) pp;
  F(state) s;
  F(real) q[K(NQ)], qdot[K(NQ)], lam[K(NLAM)];
  uint64_t h;
} F(tctx);

static int F(tinit)(void* v, int instance) {
  static const double q0[K(NQ)] = PKG_Q0;
  F(tctx)* c = (F(tctx)*)v;
  F(ref) ref;
  int i, st;
  F(default_params)(&c->p);
  F(default_plant)(&c->pp);
  for (i = 0; i < K(NQ); ++i) { c->q[i] = (F(real))(q0[i] + 0.01 * instance * (i + 1)); c->qdot[i] = 0; }
  st = F(references)(0, &ref);
  if (st) return st;
  for (i = 0; i < K(NLAM); ++i) c->lam[i] = ref.lamd[i];
  c->h = FNV0;
  return F(law_reset)(K(LAW_VSC), &c->p, &c->s, c->q, c->qdot, c->lam, 0);
}

static int F(tstep)(void* v, int k) {
  F(tctx)* c = (F(tctx)*)v;
  const F(real) dt = (F(real))1e-3;
  F(ref) ref;
  F(real) u[K(NQ)], u2[K(NQ)], sigma[K(NSIGMA)], qddot[K(NQ)], lam[K(NLAM)];
  int i, st;
  memset(sigma, 0, sizeof sigma);
  if ((st = F(references)((F(real))(k * 1e-3), &ref)) != 0) return st;
  /* a contact loss (the instances start off the constraint) is a result to compare, not an error */
  st = F(law_step)(&c->p, &c->s, c->q, c->qdot, c->lam, &ref, dt, u, sigma);
  if (st && st != K(CONTACT_LOST)) return st;
  st = F(ctc)(&c->p, c->q, c->qdot, &ref, u2);
  if (st && st != K(CONTACT_LOST)) return st;
  if ((st = F(plant)(&c->pp, c->q, c->qdot, u, qddot, lam)) != 0) return st;
  for (i = 0; i < K(NQ); ++i) { c->qdot[i] += dt * qddot[i]; c->q[i] += dt * c->qdot[i]; }
  for (i = 0; i < K(NLAM); ++i) c->lam[i] = lam[i];
  c->h = fnv(c->h, u, sizeof u);
  c->h = fnv(c->h, u2, sizeof u2);
  c->h = fnv(c->h, sigma, sizeof sigma);
  c->h = fnv(c->h, c->s.x, sizeof c->s.x);
  c->h = fnv(c->h, c->q, sizeof c->q);
  return 0;
}

static uint64_t F(tdigest)(const void* v) { return ((const F(tctx)*)v)->h; }

static int F(tsim)(uint64_t* digest) {
  static const double q0d[K(NQ)] = PKG_Q0;
  static F(real) q[NSIM * K(NQ)], u[NSIM * K(NQ)], lam[NSIM * K(NLAM)], sigma[NSIM * K(NSIGMA)];
  F(real) q0[K(NQ)], qdot0[K(NQ)];
  F(params) p;
  F(plant_params) pp;
  F(log) lg;
  int i, done = 0, st;
  for (i = 0; i < K(NQ); ++i) { q0[i] = (F(real))q0d[i]; qdot0[i] = 0; }
  F(default_params)(&p);
  F(default_plant)(&pp);
  pp.lam_noise[0] = (F(real))0.05;
  pp.seed = 7;
  memset(&lg, 0, sizeof lg);
  lg.q = q; lg.u = u; lg.lam = lam; lg.sigma = sigma;
  st = F(simulate)(K(LAW_VSC), &p, &pp, q0, qdot0, 0, (F(real))1e-3, 2, NSIM, &lg, &done);
  *digest = fnv(fnv(fnv(fnv(FNV0, q, sizeof q), u, sizeof u), lam, sizeof lam), sigma, sizeof sigma);
  return st && st != K(CONTACT_LOST) ? st : (done == NSIM ? 0 : -1);
}
