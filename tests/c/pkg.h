/* pkg.h -- generic access to one generated hybridgen package from a C harness.
 *
 * Compile with  -DPKG=<prefix> -DPKGU=<PREFIX> -DPKG_H='"<prefix>.h"' -I<package folder>.
 * F(name) is the package symbol <prefix>_name, K(NAME) the constant <PREFIX>_NAME.
 */
#ifndef HARNESS_PKG_H
#define HARNESS_PKG_H

#if !defined(PKG) || !defined(PKGU) || !defined(PKG_H)
#error "define PKG, PKGU and PKG_H (see tests/c/pkg.h)"
#endif

#include PKG_H

#define HCAT_(a, b) a##b
#define HCAT(a, b) HCAT_(a, b)
#define F(name) HCAT(PKG, _##name)
#define K(name) HCAT(PKGU, _##name)

typedef F(real) real;
typedef F(params) params_t;
typedef F(ref) ref_t;
typedef F(state) state_t;
typedef F(plant_params) plant_t;
typedef F(log) log_t;

#define NQ K(NQ)
#define NZ K(NZ)
#define NLAM K(NLAM)
#define NSIGMA K(NSIGMA)
#define NXMAX (K(NX_MAX) > 0 ? K(NX_MAX) : 1)
#define NLAWS K(NLAWS)
#define NSTATUS K(NSTATUS)

#endif
