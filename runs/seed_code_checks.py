"""The two facts docs/results.md uses to check that the seed-code scene behaves like the
published code: contacts through the walls per step, and the energy per particle
against the paper's model (one run each, phi = 1.2, f_ext = 1e-3, seed 3).

    python runs/seed_code_checks.py        (about a minute on one core)
"""
import numpy as np

import pyflow


def seam_contacts(sim):
    """(contacts through the y boundary, all contacts) of the current state."""
    x, d = sim.positions, sim.diameters
    L_x, L_y = sim.box
    pr = sim.neighbour_pairs()
    dx = x[pr[:, 0], 0] - x[pr[:, 1], 0]
    dx -= L_x * np.round(dx / L_x)
    dy = x[pr[:, 0], 1] - x[pr[:, 1], 1]
    seam = np.abs(dy) > L_y / 2
    dy -= L_y * np.round(dy / L_y)
    touch = np.hypot(dx, dy) < 0.5 * (d[pr[:, 0]] + d[pr[:, 1]])
    return int(np.sum(touch & seam)), int(np.sum(touch))


def main():
    seed_code = pyflow.Params(f_ext=1e-3, sigma_obs_force=5.0, pair_image_y=True,
                              boundary_substep=True)
    sim = pyflow.Simulation(seed_code, seed=3)
    for _ in range(10):
        sim.run(20000)
        s, a = seam_contacts(sim)
        print(f"t = {sim.time:7.0f}: {s} contacts through the walls of {a}")
    energy = {}
    for name, p in (("paper's model", pyflow.Params(f_ext=1e-3)), ("seed-code scene", seed_code)):
        sim = pyflow.Simulation(p, seed=3)
        sim.run(50000)
        r = sim.run(150000, sample_every=1000)
        energy[name] = float(np.mean(r.e_pair + r.e_wall + r.e_obs)) / p.N
        print(f"{name}: mean energy per particle over t = 5e3 to 2e4: {energy[name]:.3g}")
    paper, seed = energy["paper's model"], energy["seed-code scene"]
    print(f"ratio: {paper / seed:.2f}")


if __name__ == "__main__":
    main()
