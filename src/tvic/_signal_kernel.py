"""Compiled evaluator of :class:`tvic.profiles.Signal` (the only one; see that module)."""
import numpy as np

from ._nb import kernel, llvm_inline_kernel


@llvm_inline_kernel
def signal_eval(t, breaks, origins, poly, sins, val, d1, d2):
    """Value, first and second derivative at ``t`` of the signal whose arrays
    (:class:`tvic.profiles.SignalArrays`) are ``breaks, origins, poly, sins``, into ``val``,
    ``d1``, ``d2`` (shape (n_ch,)). Each sinusoid ``A sin(omega t + phi)`` is computed as
    ``A (sin(omega t) cos(phi) + cos(omega t) sin(phi))``: consecutive sinusoids of one
    frequency share one ``sin``/``cos`` of ``omega t`` (exact for ``phi = 0``)."""
    seg = 0
    for b in breaks:
        if t > b:
            seg += 1
    tau = t - origins[seg]
    nch = poly.shape[1]
    deg = poly.shape[2]
    nsin = sins.shape[2]
    last = np.nan  # channels often share a frequency: one sin/cos of omega t for all
    sl = 0.0
    cl = 0.0
    for c in range(nch):
        p = 0.0
        dp = 0.0
        hp = 0.0
        for k in range(deg - 1, -1, -1):
            hp = hp * tau + dp
            dp = dp * tau + p
            p = p * tau + poly[seg, c, k]
        dd = 2.0 * hp
        for j in range(nsin):
            amp = sins[seg, c, j, 0]
            if amp != 0.0:
                w = sins[seg, c, j, 1]
                arg = w * t
                if arg != last:
                    last = arg
                    sl = np.sin(arg)
                    cl = np.cos(arg)
                cp = sins[seg, c, j, 3]
                sp = sins[seg, c, j, 4]
                sn = sl * cp + cl * sp
                p += amp * sn
                dp += amp * w * (cl * cp - sl * sp)
                dd -= amp * w * w * sn
        val[c] = p
        d1[c] = dp
        d2[c] = dd



@kernel
def signal_eval_grid(ts, breaks, origins, poly, sins, vals, d1, d2):
    """:func:`signal_eval` at each time of ``ts`` (m,): values into the rows of ``vals``
    (m, n_channels); ``d1``, ``d2`` (n_channels,) are scratch."""
    for k in range(ts.shape[0]):
        signal_eval(ts[k], breaks, origins, poly, sins, vals[k], d1, d2)
