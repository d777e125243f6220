/* wip_reference[_f32] for the QEMU test (own translation unit: casadi_real). */
#include "wip_firmware.h"
#if WIP_SINGLE
#include "wip_reference_f32.h"
#define REF_FN wip_reference_f32
#else
#include "wip_reference.h"
#define REF_FN wip_reference
#endif
void qemu_reference(double t, wip_real ref[WIP_N_REF]);
void qemu_reference(double t, wip_real ref[WIP_N_REF])
{
    const casadi_real *arg[1];
    casadi_real *res[1];
    casadi_real tt = (casadi_real)t;
    arg[0] = &tt;
    res[0] = ref;
    (void)REF_FN(arg, res, 0, 0, 0);
}
