"""A plain pythonfmu model, built with pythonfmu's own builder (no project plumbing): y = k u, z its integral.
The check must work on FMUs like this one, which this project did not build."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class PlainGain(Fmi2Slave):
    author = "tests"
    description = "Plain pythonfmu model: a gain and its integral"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k, self.u, self.y, self.z = 2.0, 0.0, 0.0, 0.0
        self.register_variable(Real("k", causality=Fmi2Causality.parameter, variability="fixed", description="gain"))
        self.register_variable(Real("u", causality=Fmi2Causality.input, description="input"))
        self.register_variable(Real("y", causality=Fmi2Causality.output, description="k u"))
        self.register_variable(Real("z", causality=Fmi2Causality.output, description="integral of y"))

    def do_step(self, current_time, step_size):
        self.y = self.k * self.u
        self.z += self.y * step_size
        return True
