#!/usr/bin/env python3
"""Side-by-side peer comparison for spanwatch's OMA (issue 4, item 7).

Runs, on the SAME decimated data (written by `benches/oma.rs` with
SPANWATCH_OMA_EXPORT=DIR), each peer in its own subprocess with one BLAS
thread, and prints every tool's modes, CPU and wall time, peak memory and the
ratios against spanwatch's figures measured by the Rust bench:

  * PyOMA2 (`pyoma-2`): SSI with method="dat" (SSIdat), br = 20, orders
    2..160 step 2 (spanwatch's orders), then each of its clustering presets
    (`Clustering(quick=...)`, freqlim = (0, 20 Hz)).
  * KOMA (`koma-python`): covssi (it has no data-driven SSI), i = 20, the same
    orders, conjugate poles folded onto positive frequency, then
    find_stable_poles + PoleClusterer (HDBSCAN) with KOMA's defaults.

Usage:
  python run_peers.py --data DIR [--bench CMD] [--presets a,b,...] [--only pyoma|koma]
--bench CMD runs the Rust bench first (with SPANWATCH_OMA_EXPORT=DIR) so that
every figure comes from the same run; otherwise DIR/spanwatch.json is read.
"""
import argparse
import json
import os
import resource
import subprocess
import sys
import time

ONE_THREAD = {
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}
for k, v in ONE_THREAD.items():
    os.environ.setdefault(k, v)

ALL_PRESETS = [
    "Magalhaes", "Reynders", "Neu", "Kvaale", "Dederichs", "hdbscan",
    "affinity", "spectral", "optics", "hier_avg", "hier_sing", "hier_sing_nodc",
]


def load(data_dir):
    import numpy as np

    with open(os.path.join(data_dir, "meta.json")) as f:
        meta = json.load(f)
    raw = np.fromfile(os.path.join(data_dir, "data.f64"), dtype="<f8")
    data = raw.reshape(meta["n_samples"], len(meta["channels"]))
    return meta, data


def peak_mib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def real_shape(phi):
    """Rotate a complex shape to maximal real part, keep the real part."""
    import numpy as np

    phi = np.asarray(phi, dtype=complex)
    ang = -0.5 * np.angle(np.sum(phi * phi))
    r = np.real(phi * np.exp(1j * ang))
    return r / r[np.argmax(np.abs(r))]


def worker_pyoma(data_dir, presets):
    import numpy as np
    from pyoma2.algorithms import SSI
    from pyoma2.algorithms.data.run_params import Clustering
    from pyoma2.setup import SingleSetup

    meta, data = load(data_dir)
    fs = meta["sample_rate_hz"]
    out = {"tool": "PyOMA2", "runs": []}
    c0, w0 = time.process_time(), time.perf_counter()
    setup = SingleSetup(data, fs=fs)
    alg = SSI(name="SSIdat", method="dat", br=meta["block_rows"], ordmin=2,
              ordmax=meta["max_order"], step=2)
    setup.add_algorithms(alg)
    setup.run_by_name("SSIdat")
    out["ssi_cpu_s"] = time.process_time() - c0
    out["ssi_wall_s"] = time.perf_counter() - w0
    out["ssi_peak_mib"] = peak_mib()
    for p in presets:
        run = {"preset": p}
        try:
            c0, w0 = time.process_time(), time.perf_counter()
            alg.add_clustering(Clustering(name=p, quick=p, freqlim=(0.0, meta["freq_max_hz"])))
            alg.run_clustering(p)
            run["cpu_s"] = time.process_time() - c0
            run["wall_s"] = time.perf_counter() - w0
            res = alg.result.clustering_results[p]
            fn = np.atleast_1d(res.Fn) if res.Fn is not None else np.array([])
            xi = np.atleast_1d(res.Xi) if res.Xi is not None else np.array([])
            phi = np.atleast_2d(res.Phi) if res.Phi is not None else np.zeros((0, 0))
            modes = []
            for k in range(len(fn)):
                shape = real_shape(phi[:, k]) if phi.shape[1] > k else []
                modes.append({"frequency_hz": float(fn[k]), "damping_ratio": float(xi[k]),
                              "shape": [float(v) for v in shape]})
            run["modes"] = sorted(modes, key=lambda m: m["frequency_hz"])
        except Exception as e:  # a preset that fails is reported, not fatal
            run["error"] = f"{type(e).__name__}: {e}"
        run["peak_mib"] = peak_mib()
        out["runs"].append(run)
    out["peak_mib"] = peak_mib()
    return out


def worker_koma(data_dir):
    import numpy as np
    from koma import clustering, oma

    meta, data = load(data_dir)
    fs = meta["sample_rate_hz"]
    orders = list(range(2, meta["max_order"] + 1, 2))
    out = {"tool": "KOMA", "runs": []}
    c0, w0 = time.process_time(), time.perf_counter()
    lambd, phi, order_arr = oma.covssi(data, fs, meta["block_rows"], orders, showinfo=False)
    out["ssi_cpu_s"] = time.process_time() - c0
    out["ssi_wall_s"] = time.perf_counter() - w0
    out["ssi_peak_mib"] = peak_mib()
    run = {"preset": "find_stable_poles + PoleClusterer (defaults), conjugates folded"}
    try:
        c0, w0 = time.process_time(), time.perf_counter()
        # covssi's discard_conjugates keeps either member of each pair: fold
        # them all onto positive frequency, or every mode comes out twice.
        neg = np.imag(lambd) < 0
        lambd = np.where(neg, np.conj(lambd), lambd)
        phi = np.where(neg[np.newaxis, :], np.conj(phi), phi)
        wmax = 2 * np.pi * meta["freq_max_hz"]
        lam_s, phi_s, ord_s, _ = oma.find_stable_poles(
            lambd, phi, order_arr, s=3,
            valid_range={"freq": [0, wmax], "damping": [0, 0.2], "mpc": [0, 1]},
            indicator="freq")
        pc = clustering.PoleClusterer(lam_s, phi_s, ord_s)
        args = pc.postprocess()
        xi_c, om_c, phi_c, _, _, _ = clustering.group_clusters(*args)
        run["cpu_s"] = time.process_time() - c0
        run["wall_s"] = time.perf_counter() - w0
        modes = []
        for xi, om, ph in zip(xi_c, om_c, phi_c):
            k = int(np.argmin(np.abs(om - np.median(om))))
            modes.append({"frequency_hz": float(np.median(om) / (2 * np.pi)),
                          "damping_ratio": float(np.median(xi)),
                          "shape": [float(v) for v in real_shape(ph[:, k])]})
        run["modes"] = sorted(modes, key=lambda m: m["frequency_hz"])
    except Exception as e:
        run["error"] = f"{type(e).__name__}: {e}"
    run["peak_mib"] = peak_mib()
    out["runs"].append(run)
    out["peak_mib"] = peak_mib()
    return out


def mac(a, b):
    num = sum(x * y for x, y in zip(a, b)) ** 2
    den = sum(x * x for x in a) * sum(y * y for y in b)
    return num / den if den > 0 else 0.0


def describe(modes, truth):
    """Per true mode: the modes within 5 % of it, with errors; plus spurious ones."""
    lines, exact = [], len(modes) == len(truth)
    worst_f = worst_z = 0.0
    min_mac = 1.0
    for t in truth:
        near = [m for m in modes if abs(m["frequency_hz"] - t["frequency_hz"]) < 0.05 * t["frequency_hz"]]
        exact &= len(near) == 1
        # Nearest first; a selection that returns dozens is summarised.
        near.sort(key=lambda m: abs(m["frequency_hz"] - t["frequency_hz"]))
        if len(near) > 3:
            lines.append(f"      {t['frequency_hz']:6.2f} Hz -> {len(near)} modes within 5 %, the 3 nearest:")
        for m in near[:3]:
            df = 100 * (m["frequency_hz"] - t["frequency_hz"]) / t["frequency_hz"]
            dz = 100 * (m["damping_ratio"] - t["damping_ratio"])
            mm = mac(t["shape"], m["shape"]) if m.get("shape") else float("nan")
            worst_f, worst_z = max(worst_f, abs(df)), max(worst_z, abs(dz))
            min_mac = min(min_mac, mm) if mm == mm else min_mac
            lines.append(f"      {t['frequency_hz']:6.2f} Hz -> {m['frequency_hz']:8.4f} Hz ({df:+.3f} %), "
                         f"zeta {100 * m['damping_ratio']:.3f} % ({dz:+.3f} pp), MAC {mm:.4f}")
        if not near:
            lines.append(f"      {t['frequency_hz']:6.2f} Hz -> MISSED")
    spurious = [m for m in modes
                if not any(abs(m["frequency_hz"] - t["frequency_hz"]) < 0.05 * t["frequency_hz"] for t in truth)]
    for m in spurious[:5]:
        lines.append(f"      spurious {m['frequency_hz']:.4f} Hz zeta {100 * m['damping_ratio']:.3f} %")
    if len(spurious) > 5:
        lines.append(f"      ... and {len(spurious) - 5} more spurious modes")
    return exact, worst_f, worst_z, min_mac, lines


def spanwatch_modes(sw):
    return [{"frequency_hz": m["frequency_hz"], "damping_ratio": m["damping_ratio"],
             "shape": list(m["shape"].values())} for m in sw["modes"]]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default="/work/scratch/oma-peer-data")
    ap.add_argument("--bench", help="command running the Rust oma bench (exports into --data)")
    ap.add_argument("--presets", default=",".join(ALL_PRESETS))
    ap.add_argument("--only", choices=["pyoma", "koma"])
    ap.add_argument("--worker", choices=["pyoma", "koma"], help=argparse.SUPPRESS)
    a = ap.parse_args()

    if a.worker == "pyoma":
        print("RESULT " + json.dumps(worker_pyoma(a.data, a.presets.split(","))))
        return
    if a.worker == "koma":
        print("RESULT " + json.dumps(worker_koma(a.data)))
        return

    if a.bench:
        env = dict(os.environ, SPANWATCH_OMA_EXPORT=a.data, **ONE_THREAD)
        print(f"running the spanwatch bench: {a.bench}", flush=True)
        subprocess.run(a.bench, shell=True, check=True, env=env)
    meta, _ = load(a.data)
    with open(os.path.join(a.data, "spanwatch.json")) as f:
        sw = json.load(f)
    truth = meta["truth"]

    results = []
    for tool in ["pyoma", "koma"]:
        if a.only and a.only != tool:
            continue
        cmd = [sys.executable, os.path.abspath(__file__), "--worker", tool, "--data", a.data,
               "--presets", a.presets]
        env = dict(os.environ, **ONE_THREAD)
        w0 = time.perf_counter()
        p = subprocess.run(cmd, capture_output=True, text=True, env=env)
        line = next((l for l in p.stdout.splitlines() if l.startswith("RESULT ")), None)
        if p.returncode != 0 or line is None:
            print(f"{tool}: FAILED (exit {p.returncode})\n{p.stderr[-3000:]}")
            continue
        r = json.loads(line[len("RESULT "):])
        r["process_wall_s"] = time.perf_counter() - w0
        results.append(r)

    sw_cpu, sw_wall = sw["cpu_s"], sw["wall_s"]
    print(f"\nSYNTHETIC data: {meta['n_samples']} samples x {len(meta['channels'])} channels at "
          f"{meta['sample_rate_hz']} Hz, block rows {meta['block_rows']}, orders 2..{meta['max_order']} step 2, "
          f"one BLAS thread")
    hdr = f"{'tool / selection':58} {'modes':>5} {'exact':>5} {'CPU s':>8} {'wall s':>8} {'peak MiB':>9} {'CPU x sw':>9} {'wall x sw':>9}"
    print(hdr)
    print("-" * len(hdr))
    exact, wf, wz, mm, lines = describe(spanwatch_modes(sw), truth)
    print(f"{'spanwatch SSI-data + clustering':58} {len(sw['modes']):5d} {str(exact):>5} {sw_cpu:8.3f} "
          f"{sw_wall:8.3f} {sw['peak_rss_mib']:9.1f} {1.0:9.2f} {1.0:9.2f}")
    print("\n".join(lines))
    for r in results:
        print(f"{r['tool'] + ' SSI alone':58} {'':5} {'':5} {r['ssi_cpu_s']:8.3f} {r['ssi_wall_s']:8.3f} "
              f"{r['ssi_peak_mib']:9.1f} {r['ssi_cpu_s'] / sw_cpu:9.1f} {r['ssi_wall_s'] / sw_wall:9.1f}")
        for run in r["runs"]:
            name = f"{r['tool']} + {run['preset']}"[:58]
            if "error" in run:
                print(f"{name:58} ERROR {run['error'][:200]}")
                continue
            cpu = r["ssi_cpu_s"] + run["cpu_s"]
            wall = r["ssi_wall_s"] + run["wall_s"]
            exact, wf, wz, mm, lines = describe(run["modes"], truth)
            print(f"{name:58} {len(run['modes']):5d} {str(exact):>5} {cpu:8.3f} {wall:8.3f} "
                  f"{run['peak_mib']:9.1f} {cpu / sw_cpu:9.1f} {wall / sw_wall:9.1f}")
            print("\n".join(lines))
    print("\n(times of a peer + selection = its SSI plus that selection; ratios are against "
          "spanwatch's SSI + selection in the same run)")


if __name__ == "__main__":
    main()
