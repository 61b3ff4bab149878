"""A model's compiled functions called from Python with fresh output buffers (tests)."""
import numpy as np


class Compiled:
    """The model's compiled functions with buffers, called from Python."""

    def __init__(self, model):
        self.cm = model.compiled()
        self.w = self.cm.make_work()
        self.n, self.p = model.n_dof, model.n_params

    def M(self, q, rho):
        out = np.zeros((self.n, self.n))
        self.cm.fns.mass[0](self.cm.data, self.w, q, rho, out)
        return out

    def C(self, q, dq, rho):
        out = np.zeros((self.n, self.n))
        self.cm.fns.coriolis[0](self.cm.data, self.w, q, dq, rho, out)
        return out

    def N(self, q, rho):
        out = np.zeros(self.n)
        self.cm.fns.gravity[0](self.cm.data, self.w, q, rho, out)
        return out

    def h(self, q, dq, rho):
        out = np.zeros(self.n)
        self.cm.fns.bias[0](self.cm.data, self.w, q, dq, rho, out)
        return out

    def Y(self, q, dq, v, a):
        out = np.zeros((self.n, self.p))
        self.cm.fns.regressor[0](self.cm.data, self.w, q, dq, v, a, out)
        return out
