#!/usr/bin/env python3
"""What coherence a linear plant gives in the identification loop (issue 12).

Simulates an identified model (a `cavity identify` HDF5 file, flow only) in
the loop of the regulator the record ran with (a controller HDF5 file,
u = uw - uf, uf = K y), driven by the record's own forcing uw and by white
sensor noise of the record's variance, then computes the Fig. 5 measure on
both the simulated and the DNS record: the fraction of the bins in
St 0.25-1.2 where the coherence of uw with y and with u reaches 0.8 (scipy's
Welch, Hann, half overlap, segments of 1 / (resolution St / St per freq)).

A bin that fails for the linear, noise-free loop fails whatever the forcing
level: the measure, not the flow, sets it there.

    python3 scripts/coherence_linear_loop.py DIR/runs/reidentification/probes.h5 \
        DIR/model-140.h5 DIR/pilot-lqg-8.h5 --skip 50

Needs numpy, scipy and h5py (not the binary's dependencies).
"""
import argparse

import h5py
import numpy as np
import scipy.signal as sig


def state_space(path):
    f = h5py.File(path, "r")
    return [np.atleast_2d(f[k][:]) for k in "ABCD"]


def simulate(plant, ctrl, uw, noise):
    """The loop y = P u + noise, u = uw - K y (SISO, any feedthroughs)."""
    a, b, c, d = plant
    ak, bk, ck, dk = ctrl
    x, xk = np.zeros(len(a)), np.zeros(len(ak))
    y_out, u_out, yc_out = (np.zeros(len(uw)) for _ in range(3))
    for i in range(len(uw)):
        v = uw[i] - (ck @ xk)[0]
        yc = ((c @ x)[0] + d[0, 0] * v) / (1.0 + d[0, 0] * dk[0, 0])
        y = ((c @ x)[0] + d[0, 0] * v + noise[i]) / (1.0 + d[0, 0] * dk[0, 0])
        u = v - dk[0, 0] * y
        y_out[i], u_out[i], yc_out[i] = y, u, yc
        x = a @ x + b[:, 0] * u
        xk = ak @ xk + bk[:, 0] * y
    return y_out, u_out, yc_out


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("record")
    p.add_argument("model")
    p.add_argument("controller")
    p.add_argument("--skip", type=float, default=0.0, help="time units left out first")
    p.add_argument("--st-per-freq", type=float, default=2.0 / 0.6, help="L / (M D)")
    p.add_argument("--resolution", type=float, default=0.02, help="St")
    p.add_argument("--band", type=float, nargs=2, default=[0.25, 1.2])
    p.add_argument("--seed", type=int, default=1)
    a = p.parse_args()
    f = h5py.File(a.record, "r")
    t = f["time"][:]
    dt = t[1] - t[0]
    uw = f["uw"][:, 0]
    var = float(f.attrs["measurement_noise_variance"])
    noise = np.random.default_rng(a.seed).normal(0.0, np.sqrt(var), len(t))
    y, u, yc = simulate(state_space(a.model), state_space(a.controller), uw, noise)
    keep = t >= t[0] + a.skip
    nper = int(round(1.0 / (a.resolution / a.st_per_freq) / dt))

    def coh(x, z):
        return sig.coherence(x[keep], z[keep], fs=1 / dt, window="hann",
                             nperseg=nper, noverlap=nper // 2)

    fr, lin_y = coh(uw, y)
    _, lin_u = coh(uw, u)
    _, lin_yc = coh(uw, yc)
    _, dns_y = coh(uw, f["y"][:, 0])
    _, dns_u = coh(uw, f["u"][:, 0])
    st = fr * a.st_per_freq
    band = (st >= a.band[0]) & (st <= a.band[1])
    lin_ok = (lin_y >= 0.8) & (lin_u >= 0.8)
    dns_ok = (dns_y >= 0.8) & (dns_u >= 0.8)
    print(f"well measured: linear loop {lin_ok[band].mean():.3f}, "
          f"DNS {dns_ok[band].mean():.3f} ({band.sum()} bins)")
    print("St     linear: uw-y  uw-u  uw-y(no noise) | DNS: uw-y  uw-u")
    for i in np.where(band)[0]:
        flag = ("" if lin_ok[i] else " linear fails") + ("" if dns_ok[i] else " DNS fails")
        print(f"{st[i]:.3f}  {lin_y[i]:.3f} {lin_u[i]:.3f} {lin_yc[i]:.3f}"
              f" | {dns_y[i]:.3f} {dns_u[i]:.3f}{flag}")


if __name__ == "__main__":
    main()
