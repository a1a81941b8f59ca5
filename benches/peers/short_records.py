#!/usr/bin/env python3
"""Recall and precision of OMA on SHORT, FEW-CHANNEL records (issue 12, item 3):
spanwatch against the truth and against the peers (PyOMA2, KOMA) on the same files.

For every case (benches/short-records/*.toml: hammer and roller records of 1-3
channels at 7314.3 and 1651.6 Hz, a 12-minute single-channel traffic record at
100 Hz) and every seed:

  1. `spanwatch synth CASE.toml --seed N -o DIR/CASE-sN.mcap` (SYNTHETIC data,
     the truth in DIR/CASE-sN.truth.json);
  2. `spanwatch oma FILE --config SITE.toml --band LO-HI --json`;
  3. each peer, in its own subprocess with one BLAS thread, on the SAME file:
     the raw /accel samples read with the `mcap` Python reader, the linear
     trend removed (PyOMA2's detrend_data), decimated to the rate spanwatch
     analyses (PyOMA2's decimate_data, scipy's zero-phase IIR, in stages of at
     most 8), then SSI with spanwatch's block rows and highest order (taken
     from its JSON, so every tool sees the same model sizes) and the peer's
     own automated selection inside the band:
       * PyOMA2 SSIdat + clustering presets (`--presets`, default Magalhaes,
         Reynders, hier_avg: the Magalhaes preset is the method spanwatch's
         clustering follows);
       * KOMA covssi + find_stable_poles + PoleClusterer (HDBSCAN), defaults.
  4. scoring (rule below), one row per case: recall, precision, mean |frequency
     error| and mean |damping error| of the matched modes, for spanwatch and
     each peer, over all seeds together; and the agreement of spanwatch with
     each peer on the true modes the peer found.

Matching rule: a reported mode matches the true mode nearest to it in
frequency if it is within 2 % of it; each true mode is matched at most once (a
second mode near the same true mode is a false positive). recall = matched
true modes / true modes; precision = matched reported modes / reported modes
(a run reporting nothing adds nothing to either count of precision).

Usage:
  python short_records.py --spanwatch target/release/spanwatch --out DIR
      [--seeds 1-5] [--cases a,b] [--only pyoma|koma] [--presets a,b] [--json FILE]
"""
import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
CASES_DIR = os.path.join(ROOT, "benches", "short-records")

ONE_THREAD = {
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}
for k, v in ONE_THREAD.items():
    os.environ.setdefault(k, v)

# name, scenario, site configuration, band (Hz), decimation (as in the site file)
CASES = [
    ("hammer-3ch-7314hz", "site-7314hz.toml", "8-55", 32),
    ("hammer-1ch-1652hz", "site-1652hz.toml", "8-55", 8),
    ("roller-2ch-1652hz", "site-1652hz.toml", "8-55", 8),
    ("traffic-1ch-100hz", "site-100hz.toml", "1-20", 1),
]
MATCH_REL = 0.02


def stages(q):
    out = []
    while q > 1:
        for s in (8, 7, 6, 5, 4, 3, 2):
            if q % s == 0:
                out.append(s)
                q //= s
                break
        else:
            out.append(q)
            q = 1
    return out


def load_raw(path):
    import numpy as np
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    blocks = []
    with open(path, "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, _, _, msg in r.iter_decoded_messages(topics=["/accel"]):
            blocks.append(msg)
    fs = blocks[0].sample_rate_hz
    chans = list(blocks[0].channels)
    data = np.concatenate([np.asarray(b.data, dtype=float).reshape(-1, len(chans)) for b in blocks])
    return fs, chans, data


def peer_input(path, decimation):
    """The raw file as a peer user would prepare it, with PyOMA2's own tools."""
    from pyoma2.setup import SingleSetup

    fs, chans, data = load_raw(path)
    setup = SingleSetup(data, fs=fs)
    setup.detrend_data(type="linear")
    for q in stages(decimation):
        setup.decimate_data(q=q)
    return setup, chans


def real_shape(phi):
    import numpy as np

    phi = np.asarray(phi, dtype=complex)
    ang = -0.5 * np.angle(np.sum(phi * phi))
    r = np.real(phi * np.exp(1j * ang))
    return r / r[np.argmax(np.abs(r))]


def worker_pyoma(path, decimation, br, ordmax, band, presets):
    import numpy as np
    from pyoma2.algorithms import SSI
    from pyoma2.algorithms.data.run_params import Clustering

    setup, chans = peer_input(path, decimation)
    out = {"tool": "PyOMA2", "fs": setup.fs, "runs": []}
    t0 = time.process_time()
    kw = {}
    if len(chans) == 1:
        # MPC and MPD of a one-component shape are meaningless (PyOMA2's MPD is
        # NaN and every pole fails its hard criteria): keep only xi_max and CoV.
        kw["hc"] = {"xi_max": 0.2, "mpc_lim": None, "mpd_lim": None, "CoV_max": 0.2}
    alg = SSI(name="SSIdat", method="dat", br=br, ordmin=2, ordmax=ordmax, step=2, **kw)
    setup.add_algorithms(alg)
    setup.run_by_name("SSIdat")
    out["ssi_cpu_s"] = time.process_time() - t0
    for p in presets:
        run = {"preset": p}
        try:
            t0 = time.process_time()
            alg.add_clustering(Clustering(name=p, quick=p, freqlim=tuple(band)))
            alg.run_clustering(p)
            run["cpu_s"] = time.process_time() - t0
            res = alg.result.clustering_results[p]
            fn = np.atleast_1d(res.Fn) if res.Fn is not None else np.array([])
            xi = np.atleast_1d(res.Xi) if res.Xi is not None else np.array([])
            run["modes"] = sorted(
                [{"frequency_hz": float(f), "damping_ratio": float(z)} for f, z in zip(fn, xi)
                 if band[0] <= f <= band[1]],
                key=lambda m: m["frequency_hz"])
        except Exception as e:  # a failing preset is reported, not fatal
            run["error"] = f"{type(e).__name__}: {e}"
        out["runs"].append(run)
    return out


def worker_koma(path, decimation, br, ordmax, band):
    import numpy as np
    from koma import clustering, oma

    setup, chans = peer_input(path, decimation)
    data, fs = setup.data, setup.fs
    out = {"tool": "KOMA", "fs": fs, "runs": []}
    # KOMA's MPC range is an open interval: a one-channel shape has MPC = 1
    # exactly and would fail [0, 1].
    mpc_range = [-0.01, 1.01] if len(chans) == 1 else [0, 1]
    run = {"preset": "covssi + find_stable_poles + PoleClusterer"}
    try:
        t0 = time.process_time()
        orders = list(range(2, ordmax + 1, 2))
        lambd, phi, order_arr = oma.covssi(data, fs, br, orders, showinfo=False)
        # covssi's discard_conjugates keeps either member of a pair: fold them
        # onto positive frequency, or every mode comes out twice.
        neg = np.imag(lambd) < 0
        lambd = np.where(neg, np.conj(lambd), lambd)
        phi = np.where(neg[np.newaxis, :], np.conj(phi), phi)
        lam_s, phi_s, ord_s, _ = oma.find_stable_poles(
            lambd, phi, order_arr, s=3,
            valid_range={"freq": [2 * np.pi * band[0], 2 * np.pi * band[1]],
                         "damping": [0, 0.2], "mpc": mpc_range},
            indicator="freq")
        pc = clustering.PoleClusterer(lam_s, phi_s, ord_s)
        args = pc.postprocess()
        xi_c, om_c, _, _, _, _ = clustering.group_clusters(*args)
        run["cpu_s"] = time.process_time() - t0
        modes = [{"frequency_hz": float(np.median(om) / (2 * np.pi)),
                  "damping_ratio": float(np.median(xi))} for xi, om in zip(xi_c, om_c)]
        run["modes"] = sorted([m for m in modes if band[0] <= m["frequency_hz"] <= band[1]],
                              key=lambda m: m["frequency_hz"])
    except Exception as e:
        run["error"] = f"{type(e).__name__}: {e}"
    out["runs"].append(run)
    return out


def match(modes, truth):
    """(matched pairs [(mode, true)], false positives) by the module's rule:
    closest pairs first, each true and each reported mode used once."""
    cand = sorted(
        (abs(m["frequency_hz"] - t["frequency_hz"]) / t["frequency_hz"], i, k)
        for i, m in enumerate(modes) for k, t in enumerate(truth))
    used_m, used_t, pairs = set(), set(), []
    for d, i, k in cand:
        if d > MATCH_REL or i in used_m or k in used_t:
            continue
        used_m.add(i)
        used_t.add(k)
        pairs.append((modes[i], truth[k]))
    return pairs, len(modes) - len(pairs)


class Score:
    def __init__(self):
        self.true = self.found = self.reported = self.matched = 0
        self.df, self.dz = [], []
        self.runs = 0

    def add(self, modes, truth):
        pairs, fp = match(modes, truth)
        self.runs += 1
        self.true += len(truth)
        self.found += len(pairs)
        self.reported += len(modes)
        self.matched += len(pairs)
        for m, t in pairs:
            self.df.append(abs(m["frequency_hz"] - t["frequency_hz"]) / t["frequency_hz"])
            self.dz.append(abs(m["damping_ratio"] - t["damping_ratio"]))
        return pairs

    def row(self):
        rec = self.found / self.true if self.true else float("nan")
        prec = self.matched / self.reported if self.reported else float("nan")
        df = 100 * sum(self.df) / len(self.df) if self.df else float("nan")
        dz = 100 * sum(self.dz) / len(self.dz) if self.dz else float("nan")
        return rec, prec, df, dz


def parse_seeds(s):
    if "-" in s:
        a, b = s.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(x) for x in s.split(",")]


def run_peer(tool, path, decimation, br, ordmax, band, presets):
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", tool, "--file", path,
           "--decimation", str(decimation), "--br", str(br), "--ordmax", str(ordmax),
           "--band", f"{band[0]}-{band[1]}", "--presets", ",".join(presets)]
    env = dict(os.environ, **ONE_THREAD)
    w0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    line = next((l for l in p.stdout.splitlines() if l.startswith("RESULT ")), None)
    if p.returncode != 0 or line is None:
        return {"tool": tool, "error": f"exit {p.returncode}: {p.stderr[-2000:]}", "runs": []}
    r = json.loads(line[len("RESULT "):])
    r["wall_s"] = time.perf_counter() - w0
    return r


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--spanwatch", default=os.path.join(ROOT, "target", "release", "spanwatch"))
    ap.add_argument("--out", default=os.path.join(ROOT, "target", "short-records"))
    ap.add_argument("--seeds", default="1-5")
    ap.add_argument("--cases", default=",".join(c[0] for c in CASES))
    ap.add_argument("--only", choices=["pyoma", "koma", "none"])
    ap.add_argument("--presets", default="Magalhaes,Reynders,hier_avg")
    ap.add_argument("--json", help="write every run's modes and scores here")
    ap.add_argument("--worker", choices=["pyoma", "koma"], help=argparse.SUPPRESS)
    ap.add_argument("--file", help=argparse.SUPPRESS)
    ap.add_argument("--decimation", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--br", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--ordmax", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--band", help=argparse.SUPPRESS)
    a = ap.parse_args()
    presets = a.presets.split(",")

    if a.worker:
        band = [float(x) for x in a.band.split("-")]
        if a.worker == "pyoma":
            r = worker_pyoma(a.file, a.decimation, a.br, a.ordmax, band, presets)
        else:
            r = worker_koma(a.file, a.decimation, a.br, a.ordmax, band)
        print("RESULT " + json.dumps(r))
        return

    os.makedirs(a.out, exist_ok=True)
    tools = [t for t in ("pyoma", "koma") if a.only in (None, t)]
    wanted = set(a.cases.split(","))
    all_runs = []
    table = []
    for name, site, band_s, decimation in CASES:
        if name not in wanted:
            continue
        band = [float(x) for x in band_s.split("-")]
        sw = Score()
        peers = {}
        agree = {}
        meta = None
        sw_cpu = []
        for seed in parse_seeds(a.seeds):
            mcap = os.path.join(a.out, f"{name}-s{seed}.mcap")
            subprocess.run([a.spanwatch, "synth", os.path.join(CASES_DIR, name + ".toml"),
                            "--seed", str(seed), "-o", mcap], check=True, capture_output=True)
            with open(mcap[:-5] + ".truth.json") as f:
                truth_all = json.load(f)
            truth = truth_all["modes_at_channels"]
            p = subprocess.run([a.spanwatch, "oma", mcap, "--config", os.path.join(CASES_DIR, site),
                                "--band", band_s, "--json", "--quiet"],
                               check=True, capture_output=True, text=True)
            r = json.loads(p.stdout)
            sw_cpu.append(r["cpu_s"])
            sw_modes = [{"frequency_hz": m["frequency_hz"], "damping_ratio": m["damping_ratio"]}
                        for m in r["modes"]]
            sw_pairs = sw.add(sw_modes, truth)
            sw_true = {t["frequency_hz"] for _, t in sw_pairs}
            meta = meta or {
                "channels": len(truth[0]["shape"]), "rate": truth_all["scenario"]["sample_rate_hz"],
                "duration": truth_all["duration_s"], "truth": [t["frequency_hz"] for t in truth]}
            run = {"case": name, "seed": seed, "truth": truth, "spanwatch": r["modes"],
                   "spanwatch_reliability": r["reliability"], "spanwatch_rejected": r["rejected"],
                   "settings": r["settings"], "peers": {}}
            s = r["settings"] or {"block_rows": 20, "max_order": 40}
            br, ordmax = s["block_rows"], s["max_order"]
            used_band = r["band_hz"]
            for tool in tools:
                pr = run_peer(tool, mcap, decimation, br, ordmax, used_band, presets)
                run["peers"][tool] = pr
                for pres in pr.get("runs", []):
                    key = f"{pr['tool']} {pres['preset']}" if tool == "pyoma" else "KOMA"
                    if "error" in pres:
                        peers.setdefault(key, Score()).runs += 1
                        continue
                    pairs = peers.setdefault(key, Score()).add(pres["modes"], truth)
                    # Agreement: of the true modes this peer found, the share spanwatch found too.
                    ag = agree.setdefault(key, [0, 0])
                    for _, t in pairs:
                        ag[1] += 1
                        ag[0] += t["frequency_hz"] in sw_true
                if "error" in pr:
                    print(f"{name} seed {seed}: {tool} failed: {pr['error'][:300]}", file=sys.stderr)
            all_runs.append(run)
            print(f"{name} seed {seed}: spanwatch {[round(m['frequency_hz'], 3) for m in sw_modes]} "
                  f"({r['reliability']['verdict']})", file=sys.stderr)
        table.append((name, meta, sw, peers, agree, sw_cpu))

    hdr = (f"{'case':20} {'ch':>2} {'rate Hz':>8} {'T s':>6} {'true modes Hz':24} "
           f"{'tool':28} {'recall':>6} {'prec.':>6} {'|df| %':>7} {'|dz| pp':>7} {'agree':>6}")
    print(f"\nSYNTHETIC short records, seeds {a.seeds}; match: within {100 * MATCH_REL:.0f} % of the "
          f"nearest true mode, each true mode once")
    print(hdr)
    print("-" * len(hdr))
    for name, meta, sw, peers, agree, cpu in table:
        truth_s = "/".join(f"{f:g}" for f in meta["truth"])
        lead = f"{name:20} {meta['channels']:2d} {meta['rate']:8g} {meta['duration']:6.0f} {truth_s:24}"
        rec, prec, df, dz = sw.row()
        print(f"{lead} {'spanwatch':28} {rec:6.2f} {prec:6.2f} {df:7.3f} {dz:7.3f} {'':>6}")
        for key, sc in peers.items():
            rec, prec, df, dz = sc.row()
            ag = agree.get(key, [0, 0])
            ags = f"{ag[0]}/{ag[1]}" if ag[1] else "-"
            print(f"{'':20} {'':2} {'':8} {'':6} {'':24} {key[:28]:28} {rec:6.2f} {prec:6.2f} "
                  f"{df:7.3f} {dz:7.3f} {ags:>6}")
    print("\nagree = true modes found by the peer that spanwatch also reports / true modes found by "
          "the peer (all seeds)")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(all_runs, f, indent=1)


if __name__ == "__main__":
    main()
