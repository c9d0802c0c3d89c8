"""Controllers of one's own that fail, each in its own way (tests/test_user_controller.py)."""

import numpy as np

from sim.control.user import UserController


class Zero(UserController):
    def step(self, inputs):
        return np.zeros(6)


class Raises(UserController):
    def step(self, inputs):
        if inputs.t > 0.025:
            raise ValueError("a bug of mine")
        return np.zeros(6)


class Loops(UserController):
    def step(self, inputs):
        while inputs.t > 0.025:
            pass
        return np.zeros(6)


class Hog(UserController):
    def step(self, inputs):
        self.keep = np.ones((2 << 30) // 8)  # 2 GB
        return np.zeros(6)


class AsksH(UserController):
    def step(self, inputs):
        return np.linalg.solve(inputs.H, inputs.q)


class Net(UserController):
    PORT = 0

    def reset(self, setup, first, V_hold):
        import socket

        with open(__file__ + ".port") as f:
            port = int(f.read())
        socket.create_connection(("127.0.0.1", port), timeout=2).close()

    def step(self, inputs):
        return np.zeros(6)
