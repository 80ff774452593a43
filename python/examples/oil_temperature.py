"""The paper's oil-temperature comparison: the default 16 t machine at 80 and 90 °C.

    python3 python/examples/oil_temperature.py [out.png]
"""
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import excavator_dyn as ed

runs = {t: ed.run(ed.example(temperature_c=t)) for t in (80, 90)}  # both compute at once

fig, axes = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
for t, r in runs.items():
    axes[0].plot(r.t, r.exact["theta3"], label=f"{t} °C")
    axes[1].plot(r.t, r.exact["theta1"], label=f"{t} °C")
    axes[2].plot(r.t, r.far_track_n / 1e3, label=f"{t} °C")
axes[0].set_ylabel("θ3 boom [rad]")
axes[1].set_ylabel("θ1 tilt [rad]")
axes[2].set_ylabel("far track [kN]")
axes[2].set_xlabel("t [s]")
axes[2].axhline(0.0, color="k", lw=0.5)
for ax in axes:
    ax.legend(loc="upper right")
    ax.grid(alpha=0.3)
axes[0].set_title("Default 16 t machine, θ̇3(0) = −2 rad/s: exact modal solution")
fig.tight_layout()
fig.savefig(sys.argv[1] if len(sys.argv) > 1 else "oil-temperature.png", dpi=80)

for t, r in runs.items():
    s = r.summary
    boom = s["coordinates"]["theta3"]
    first = min((m for m in r.modes["complex"] if m["kind"] == "underdamped"),
                key=lambda m: m["frequency_hz"])
    print(f"{t} °C: lowest mode {first['frequency_hz']:.3f} Hz, ζ = {first['damping_ratio']:.4f}; "
          f"θ3 peak {boom['peak']:.4f} rad, period {boom['period_s']:.3f} s, "
          f"damping time {boom['damping_time_s']:.2f} s; "
          f"stability margin {s['stability']['margin']:.2f}")
