"""A deliberately broken plain pythonfmu model: its fourth step fails (``do_step`` returns False)."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class PlainBroken(Fmi2Slave):
    author = "tests"
    description = "Plain pythonfmu model whose fourth step fails"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u, self.y = 0.0, 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input, description="input"))
        self.register_variable(Real("y", causality=Fmi2Causality.output, description="the input"))

    def do_step(self, current_time, step_size):
        self.y = self.u
        return current_time < 0.0025
