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

The whole command (issue 12, item 4):
  python run_peers.py --whole REC.mcap --spanwatch BIN [--config CFG] [--data DIR] [--repeat N]
times `spanwatch oma REC --json` end to end (decode, decimation, three SSI
settings, selection; wall and CPU of the child), then, in the same run, the
same chain as a plain numpy/scipy script (read the /accel blocks, the
two-stage Butterworth anti-alias decimation by 64 with sosfilt) and KOMA's
covssi + clustering on the decimated data that script made, with spanwatch's
base block rows and orders, one BLAS thread. spanwatch and KOMA run N times
(default 3), alternating; prints each one's best, the ratios and the paired
ratios (min, median, max).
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


def read_accel(path):
    """All /accel samples of a format-v1 recording, (n, channels) float32,
    the CDR parsed by hand (the dynamic decoder takes minutes for 55 M floats)."""
    import struct

    import numpy as np
    from mcap.reader import make_reader

    blocks, channels, rate = [], None, None
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(topics=["/accel"]):
            b = message.data
            p = 4 + 16  # encapsulation, first_sample_ns, seq
            rate = struct.unpack_from("<d", b, p)[0]
            p += 8
            (n,) = struct.unpack_from("<I", b, p)
            p += 4
            names = []
            for _ in range(n):
                (k,) = struct.unpack_from("<I", b, p)
                names.append(b[p + 4:p + 4 + k - 1].decode())
                p = (p + 4 + k + 3) & ~3
            (m,) = struct.unpack_from("<I", b, p)
            p += 4
            blocks.append(np.frombuffer(b, dtype="<f4", count=m, offset=p).reshape(-1, n))
            channels = names
    return np.concatenate(blocks), channels, rate


def scipy_decimate(x, fs, factor=64):
    """spanwatch's anti-alias design (dsp::decimate): stages of 8, Butterworth
    order 6 at the output rate, then order 12 at 0.3375 x the output rate."""
    import numpy as np
    from scipy import signal

    y = x.astype(np.float64)
    fs_out = fs / factor
    rate = fs
    stages = [8, 8] if factor == 64 else [factor]
    for s, m in enumerate(stages):
        last = s + 1 == len(stages)
        order, fc = (12, 0.3375 * fs_out) if last else (6, min(fs_out, 0.45 * rate))
        sos = signal.butter(order, fc, btype="low", fs=rate, output="sos")
        y = signal.sosfilt(sos, y, axis=0)[::m]
        rate /= m
    return y, rate


def whole(a):
    import numpy as np

    def spanwatch_once():
        c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        w0 = time.perf_counter()
        p = subprocess.run([a.spanwatch, "oma", a.whole, "--config", a.config, "--json", "--quiet"],
                           capture_output=True, text=True, check=True)
        wall = time.perf_counter() - w0
        c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
        return wall, cpu, json.loads(p.stdout)

    sw_wall, sw_cpu, rep = spanwatch_once()
    st = rep["settings"]

    c0, w0 = time.process_time(), time.perf_counter()
    raw, channels, fs = read_accel(a.whole)
    read_s = time.perf_counter() - w0
    dec, fs_out = scipy_decimate(raw, fs)
    py_cpu, py_wall = time.process_time() - c0, time.perf_counter() - w0
    n_raw = raw.shape[0]
    del raw
    # The rows spanwatch analyses: the anti-alias start-up (its memory) cut.
    skip = int(round((n_raw / fs - rep["seconds"]) * fs_out))
    dec = np.ascontiguousarray(dec[max(skip, 0):])

    os.makedirs(a.data, exist_ok=True)
    dec.astype("<f8").tofile(os.path.join(a.data, "data.f64"))
    truth = []
    tpath = a.whole[:-len(".mcap")] + ".truth.json" if a.whole.endswith(".mcap") else None
    if tpath and os.path.exists(tpath):
        with open(tpath) as f:
            truth = json.load(f).get("modes_at_channels", [])
    meta = {"sample_rate_hz": fs_out, "n_samples": dec.shape[0], "channels": channels,
            "block_rows": st["block_rows"], "max_order": st["max_order"],
            "freq_max_hz": rep["band_hz"][1], "truth": truth}
    with open(os.path.join(a.data, "meta.json"), "w") as f:
        json.dump(meta, f)
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", "koma", "--data", a.data]
    # spanwatch and KOMA alternate, so that each pair is measured in the same
    # minute of a host whose speed drifts; each tool's best and the paired
    # ratios are printed.
    sw_runs, k_runs = [], []
    for _ in range(a.repeat):
        sw_runs.append(spanwatch_once())
        p = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, **ONE_THREAD))
        line = next((l for l in p.stdout.splitlines() if l.startswith("RESULT ")), None)
        if p.returncode != 0 or line is None:
            print(f"KOMA: FAILED (exit {p.returncode})\n{p.stderr[-3000:]}")
            return
        k = json.loads(line[len("RESULT "):])
        krun = k["runs"][0]
        k_runs.append((k["ssi_wall_s"] + krun.get("wall_s", float("nan")),
                       k["ssi_cpu_s"] + krun.get("cpu_s", float("nan")), k, krun))
    ratios = sorted(kr[0] / sr[0] for sr, kr in zip(sw_runs, k_runs))
    sw_wall, sw_cpu, rep = min(sw_runs, key=lambda r: r[0])
    k_wall, k_cpu, k, krun = min(k_runs, key=lambda r: r[0])

    print(f"\nwhole command on {a.whole}: {n_raw} samples x {len(channels)} channels at {fs} Hz "
          f"-> {dec.shape[0]} rows at {fs_out} Hz; spanwatch's base setting i = {st['block_rows']}, "
          f"orders {st['min_order']}..{st['max_order']} step {st['order_step']} "
          f"(+ {len(rep['cross_check_settings'])} cross-check settings); {os.cpu_count()} cores, "
          f"one BLAS thread for the peers")
    hdr = f"{'what':64} {'wall s':>8} {'CPU s':>8} {'peer wall / spanwatch wall':>27}"
    print(hdr)
    print("-" * len(hdr))
    print(f"{f'spanwatch oma (decode, decimation, 3 x SSI, selection), best of {a.repeat}':64} {sw_wall:8.3f} {sw_cpu:8.3f} {1.0:27.2f}")
    print(f"{'numpy/scipy: read /accel + sosfilt decimation (same design)':64} {py_wall:8.3f} {py_cpu:8.3f} {py_wall / sw_wall:27.2f}")
    print(f"{'  of which reading the blocks (mcap reader, hand CDR)':64} {read_s:8.3f} {'':8} {'':27}")
    print(f"{f'KOMA covssi + find_stable_poles + PoleClusterer, best of {a.repeat}':64} {k_wall:8.3f} {k_cpu:8.3f} {k_wall / sw_wall:27.2f}")
    print(f"{'  of which covssi':64} {k['ssi_wall_s']:8.3f} {k['ssi_cpu_s']:8.3f} {'':27}")
    print(f"KOMA / spanwatch wall, paired runs: min {ratios[0]:.2f}, median {ratios[len(ratios) // 2]:.2f}, "
          f"max {ratios[-1]:.2f} ({len(ratios)} pairs)")
    print(f"spanwatch modes: " + ", ".join(f"{m['frequency_hz']:.3f} Hz {100 * m['damping_ratio']:.2f} %"
                                          for m in rep["modes"]))
    if "modes" in krun:
        near = [m for m in krun["modes"] if any(abs(m["frequency_hz"] - t["frequency_hz"]) < 0.05 * t["frequency_hz"] for t in truth)] if truth else krun["modes"]
        print(f"KOMA modes ({len(krun['modes'])}, those within 5 % of a true mode): "
              + ", ".join(f"{m['frequency_hz']:.3f} Hz {100 * m['damping_ratio']:.2f} %" for m in near[:6]))
    else:
        print(f"KOMA clustering: {krun.get('error')}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default="/work/scratch/oma-peer-data")
    ap.add_argument("--bench", help="command running the Rust oma bench (exports into --data)")
    ap.add_argument("--presets", default=",".join(ALL_PRESETS))
    ap.add_argument("--only", choices=["pyoma", "koma"])
    ap.add_argument("--worker", choices=["pyoma", "koma"], help=argparse.SUPPRESS)
    ap.add_argument("--whole", help="a recording: time `spanwatch oma` on it against KOMA")
    ap.add_argument("--repeat", type=int, default=3,
                    help="--whole: alternating runs of spanwatch and KOMA (default 3)")
    ap.add_argument("--spanwatch", default="target/release/spanwatch")
    ap.add_argument("--config", default="config/frp-footbridge.toml")
    a = ap.parse_args()

    if a.whole:
        whole(a)
        return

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
