/* Ipopt 3.11 compatibility for CasADi's generated Ipopt code, which targets Ipopt 3.14.
 *
 * 3.14 ships <coin-or/IpStdCInterface.h> with the types ipindex/ipnumber and C99 bool
 * callbacks; 3.11 (Debian bookworm) ships <coin/IpStdCInterface.h> with Index/Number and
 * callbacks returning Bool, an int. `make build` puts this directory first on the include
 * path only when pkg-config reports an Ipopt older than 3.14.
 */
#ifndef SEADRONE_IPOPT311_COMPAT_H
#define SEADRONE_IPOPT311_COMPAT_H
#include <coin/IpStdCInterface.h>
typedef Index ipindex;
typedef Number ipnumber;
/* The callbacks must have 3.11's exact signature (returning int), so bool is Bool here. */
#define bool Bool
#define true 1
#define false 0
#endif
