"""Choosing thresholds: the paper's printed values against the ones derived from its conditions.

``evgrid.paper_thresholds`` gives the values printed in Section IV-C; ``evgrid.derive_thresholds``
applies the paper's conditions in closed form (appendix, eqs. 12-23). The figure plots delta, the
bound on the evolution a dynamic cell must reach, against the prediction's discount rate
alpha_pred, for both, and for frames of 2 and 4 elements.

Run: ``python examples/plot_thresholds.py [OUT.png]``
"""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from _common import save

import evgrid

alphas = np.linspace(0.02, 0.48, 47)
curves = {
    "printed (paper)": [evgrid.paper_thresholds(a).delta for a in alphas],
    "derived, n = 2": [evgrid.derive_thresholds(a).delta for a in alphas],
    "derived, n = 4": [evgrid.derive_thresholds(a, n_elements=4).delta for a in alphas],
}
fig, axes = plt.subplots(1, 2, figsize=(9, 3.8), sharey=True)
for name, values in curves.items():
    values = np.asarray(values)
    for k, ax in enumerate(axes):
        ax.plot(alphas, values[:, k], label=name)
for k, ax in enumerate(axes):
    ax.axvline(0.2, color="0.6", ls=":", lw=1)
    ax.set(xlabel="alpha_pred", title=f"delta_{k + 1} ({'m(empty)' if k == 0 else 'DifBetP'})")
axes[0].set_ylabel("threshold")
axes[1].legend(fontsize=8)
fig.suptitle("The threshold delta: printed against derived (dotted: the paper's alpha_pred = 0.2)")
t = evgrid.paper_thresholds(0.2)
print(f"alpha_pred = 0.2, printed: epsilon {t.epsilon}, eta {t.eta}, delta {t.delta}")
d = evgrid.derive_thresholds(0.2)
print(f"alpha_pred = 0.2, derived: epsilon {d.epsilon}, eta {d.eta}, delta {d.delta}")
save(fig, "thresholds.png")
