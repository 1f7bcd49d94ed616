# ---
# jupyter:
#   jupytext:
#     formats: py:percent,ipynb
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # A tour of csc's tables
#
# What `csc extract`, `csc profile` and `csc replay` write, read back with pandas: the
# extracted drives, the speed profile of the shared space, and one drive replayed at two
# lateral scaling factors. Point `CSC_DEMO` at a demo folder (`make demo` writes `demo/`).

# %%
import os
from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd

from csc.workspace import Workspace

ws = Workspace.at(Path(os.environ.get("CSC_DEMO", "../demo")))  # demo/data, demo/profiles, ...
data, profiles, replay = ws.data, ws.profiles, ws.replay
drives = ws.drives()  # the extracted drive folders, sorted
print(f"{len(drives)} extracted drives under {data}")

# %% [markdown]
# ## The extracted tables of one drive

# %%
drive = drives[0]
odometry = pd.read_parquet(drive / "odometry.parquet")
frames = pd.read_parquet(drive / "frames.parquet")
detections = pd.read_parquet(drive / "detections.parquet")
pedestrians = pd.read_parquet(drive / "pedestrians.parquet")
print(drive.name)
print(f"odometry {len(odometry)} rows, frames {len(frames)}, person boxes {len(detections)}, "
      f"3D pedestrians {len(pedestrians)}")
odometry[["t", "speed_kph", "yaw_rate", "lat", "lon"]].describe()

# %% [markdown]
# ## The speed profile (context layer)
#
# `csc profile --road shared --road semi-shared` writes this table: the mean speed the
# driver drove per density bin.

# %%
shared = pd.read_csv(next(profiles.glob("shared*.csv")))
shared[["density_bin", "n_samples", "mean_kph", "std_kph", "ci95_low_kph", "ci95_high_kph"]]

# %%
fig, ax = plt.subplots(figsize=(5, 3))
ax.errorbar(
    shared["density_bin"], shared["mean_kph"],
    yerr=[shared["mean_kph"] - shared["ci95_low_kph"], shared["ci95_high_kph"] - shared["mean_kph"]],
    fmt="o-", capsize=3,
)
ax.set_xlabel("persons in the front camera")
ax.set_ylabel("mean speed (km/h)")
ax.set_title("Shared space: speed against density")

# %% [markdown]
# ## Two lateral scaling factors compared
#
# `timeline.parquet` has one row per time step and scale. A lower k counts people beside the
# path as nearer, so the controller is more conservative.

# %%
timeline = pd.read_parquet(replay / drive.name / "timeline.parquet")
scales = sorted(timeline["scale"].unique())
low, high = scales[0], scales[-1]
summary = (
    timeline.assign(diff_kph=timeline["final_kph"] - timeline["driver_kph"])
    .groupby("scale")[["final_kph", "diff_kph"]]
    .mean()
)
print(summary)
assert summary.loc[low, "final_kph"] <= summary.loc[high, "final_kph"] + 1e-9

# %%
fig, ax = plt.subplots(figsize=(8, 3))
for k in (low, high):
    part = timeline[timeline["scale"] == k]
    ax.plot(part["t"] - part["t"].iloc[0], part["final_kph"], label=f"controller, k = {k:g}")
ax.plot(part["t"] - part["t"].iloc[0], part["driver_kph"], color="black", label="driver")
ax.set_xlabel("time (s)")
ax.set_ylabel("speed (km/h)")
ax.legend()

# %% [markdown]
# ## Metrics per road type
# `metrics.csv`: how much slower (negative) the controller is than the driver, and which
# layer binds.

# %%
metrics = pd.read_csv(replay / "metrics.csv")
metrics[metrics["drive"] == drive.name]
