"""The model-interface table (``fmu_src.interface``) and what is taken from it: the loop's wiring against the models'
own tables, the result columns, the pythonfmu models and the generated C header of the native FMUs."""

from __future__ import annotations

import ctypes
import math

import numpy as np

from fmu_src.fmi.controller import UnicycleController
from fmu_src.fmi.plant import UnicyclePlant
from fmu_src.fmi.reference import UnicycleReference
from fmu_src.interface import (COMMANDS, CONNECTIONS, CONTROLLER_MODEL, DESIGN_NUMBERS, DIAGNOSTICS, ELEMENTS,
                               FEEDBACK, MODELS, MPC, MPC_STATUS_CODES, OUTPUTS, PERTURBATION_KINDS, POSE, RECORDED,
                               REFERENCE, REFERENCE_PARAMETERS, SAMPLED, SEQUENTIAL_ORDER, VARIANTS, inputs_of)
from fmu_src.native.compiler import compile_shared
from fmu_src.native.interface_header import write_interface_header
from fmu_src.native.package import NATIVE_DIR, fmi_headers, layer_defines, variables_header
from fmu_src.law import ControlLaw
from orchestrator.results import COLUMNS, dtype


def _variables(element: str) -> dict:
    return {v.name: v for v in MODELS[ELEMENTS[element]].variables}


def _names(model, causality: str) -> tuple:
    return tuple(v.name for v in model.variables if v.causality == causality)


def test_every_connection_joins_an_output_to_an_input_of_one_type_and_unit():
    for c in CONNECTIONS:
        out, into = _variables(c.source)[c.source_var], _variables(c.target)[c.target_var]
        assert (out.causality, into.causality) == ("output", "input"), c
        assert (out.type, out.unit) == (into.type, into.unit), c


def test_every_input_is_driven_by_exactly_one_connection():
    for element, model in ELEMENTS.items():
        driven = [c.target_var for c in inputs_of(element)]
        assert sorted(driven) == sorted(_names(MODELS[model], "input")), element
    assert [c.target for c in CONNECTIONS if c.target not in ELEMENTS] == []


def test_the_sequential_order_steps_each_element_once_the_sampled_controller_before_its_sources():
    assert sorted(SEQUENTIAL_ORDER) == sorted(ELEMENTS) and set(SAMPLED) <= set(ELEMENTS)
    # the masters take a point's row once the sampled elements have stepped: they come first in the order
    assert set(SEQUENTIAL_ORDER[:len(SAMPLED)]) == set(SAMPLED)
    # Gauss-Seidel without delay: whatever drives the sampled controller is stepped after it
    for c in CONNECTIONS:
        if c.target in SAMPLED:
            assert SEQUENTIAL_ORDER.index(c.source) > SEQUENTIAL_ORDER.index(c.target), c


def test_a_master_records_what_it_connects_and_the_system_outputs_are_recorded():
    for c in CONNECTIONS:
        assert c.source_var in RECORDED[c.source], c
    for element, name in OUTPUTS:
        assert name in RECORDED[element] and _variables(element)[name].causality == "output"
    for element, names in RECORDED.items():
        assert all(_variables(element)[n].causality == "output" for n in names), element


def test_the_result_columns_are_the_recorded_outputs_with_their_fmi_types():
    assert COLUMNS == ("time", *POSE, *REFERENCE, *COMMANDS, *(d.name for d in DIAGNOSTICS))
    types = {name: v.type for element, names in RECORDED.items() for name, v in _variables(element).items()
             if name in names}
    for name in COLUMNS[1:]:
        expected = np.float64 if types[name] == "Real" else np.int64
        assert dtype()[name] == expected, name


def test_the_controller_outputs_the_commands_then_the_diagnostics_and_shows_the_design_numbers():
    assert _names(CONTROLLER_MODEL, "output") == (*COMMANDS, *(d.name for d in DIAGNOSTICS))
    assert _names(CONTROLLER_MODEL, "calculatedParameter") == tuple(n.name for n in DESIGN_NUMBERS)
    for d in DIAGNOSTICS:
        v = _variables("controller")[d.name]
        assert (v.type, v.unit, v.description) == (d.type, d.unit, d.description)
        assert v.variability == ("continuous" if d.type == "Real" else "discrete")


def test_the_law_computes_each_diagnostic_under_its_name_and_type(designs, scenario):
    """``Diagnostics.values()`` is in the table's order: each name carries the field of that name, as a float for a
    Real diagnostic and an int for an Integer or Boolean one."""
    for variant, design in designs.items():
        law = ControlLaw(design)
        r = scenario.reference().sample(0.0)
        for k in range(3):
            *_, d = law.step(k * scenario.step_size, scenario.pose0, (r.x, r.y, r.theta, r.v, r.omega),
                             scenario.step_size)
        fields = {"e1": d.e[0], "e2": d.e[1], "e3": d.e[2], "s_norm": d.s_norm, "u0_1": d.u0[0], "u0_2": d.u0[1],
                  "u1_1": d.u1[0], "u1_2": d.u1[1], "zeta": d.zeta, "mode": d.mode, "V_z": d.V_z,
                  "mpc_status": d.mpc_status, "mpc_solve_time": d.mpc_solve_time, "mpc_calls": d.mpc_calls,
                  "mpc_failures": d.mpc_failures, "saturated_v": d.saturated_v,
                  "saturated_omega": d.saturated_omega, "included": d.included,
                  **{f"z_lower_{i + 1}": d.z[i] for i in range(3)},
                  **{f"z_upper_{i + 1}": d.z[i + 3] for i in range(3)}}
        values = d.values()
        assert len(values) == len(DIAGNOSTICS) == len(fields), variant
        for diagnostic, value in zip(DIAGNOSTICS, values):
            expected = fields[diagnostic.name]
            assert value == expected or math.isnan(value) and math.isnan(expected), (variant, diagnostic.name)
            assert type(value) is (float if diagnostic.type == "Real" else int), (variant, diagnostic.name, value)


def test_the_pythonfmu_models_are_the_tables():
    for cls in (UnicycleReference, UnicycleController, UnicyclePlant):
        model = MODELS[cls.__name__]
        assert cls.VARIABLES is model.variables and cls.description == model.description


def test_the_generated_c_header_numbers_what_the_table_names(tmp_path):
    """``unicycle_interface.h`` compiled with the controller's ``model_variables.h``: every index, value reference,
    code and name the C files use is the table's."""
    write_interface_header(tmp_path)
    (tmp_path / "model_variables.h").write_text(variables_header(CONTROLLER_MODEL.name, CONTROLLER_MODEL.variables,
                                                                 {}))
    diag = ", ".join(f"UNICYCLE_DIAG_{d.name.upper()}" for d in DIAGNOSTICS)
    status = ", ".join(f"UNICYCLE_MPC_STATUS_{name.upper()}" for name in MPC_STATUS_CODES)
    kinds = ", ".join(f"UNICYCLE_PERTURBATION_{k.upper()}" for k in PERTURBATION_KINDS)
    references = ", ".join(f"UNICYCLE_REFERENCE_KIND_{k.upper()}" for k in REFERENCE_PARAMETERS)
    (tmp_path / "probe.c").write_text(f"""\
#include "fmi2_layer.h"
#include "model_variables.h"
#include "unicycle_interface.h"
const int n_diagnostics = UNICYCLE_N_DIAGNOSTICS, n_variants = UNICYCLE_N_VARIANTS;
const int n_numbers = UNICYCLE_N_DESIGN_NUMBERS, n_kinds = UNICYCLE_N_PERTURBATION_KINDS;
const int diag_index[] = {{{diag}}};
const fmi2ValueReference diag_vr[] = UNICYCLE_DIAGNOSTIC_VRS;
const fmi2ValueReference number_vr[] = UNICYCLE_DESIGN_NUMBER_VRS;
const char *const number_names[] = UNICYCLE_DESIGN_NUMBER_NAMES;
const char *const variant_names[] = UNICYCLE_VARIANT_NAMES;
const char variant_list[] = UNICYCLE_VARIANT_LIST;
const int status[] = {{{status}}};
const int status_range[] = {{UNICYCLE_MPC_STATUS_MIN, UNICYCLE_MPC_STATUS_MAX}};
const int modes[] = {{UNICYCLE_MODE_FEEDBACK, UNICYCLE_MODE_MPC}};
const int kind_index[] = {{{kinds}}};
const char *const kind_names[] = UNICYCLE_PERTURBATION_KIND_NAMES;
const char *const reference_kinds[] = {{{references}}};
const Fmi2lVariable *variables = FMI2L_VARIABLES;
""")
    lib = ctypes.CDLL(str(compile_shared([tmp_path / "probe.c"], tmp_path / "probe.so",
                                         include_dirs=(tmp_path, NATIVE_DIR, fmi_headers()),
                                         defines=layer_defines())))

    def ints(name, n, kind=ctypes.c_int):
        return list((kind * n).in_dll(lib, name))

    def strings(name, n):
        return [s.decode() for s in (ctypes.c_char_p * n).in_dll(lib, name)]

    n = len(DIAGNOSTICS)
    assert ints("n_diagnostics", 1) == [n] and ints("n_variants", 1) == [len(VARIANTS)]
    assert ints("n_numbers", 1) == [len(DESIGN_NUMBERS)] and ints("n_kinds", 1) == [len(PERTURBATION_KINDS)]
    assert ints("diag_index", n) == list(range(n))
    vr = {v.name: i for i, v in enumerate(CONTROLLER_MODEL.variables)}
    assert ints("diag_vr", n, ctypes.c_uint) == [vr[d.name] for d in DIAGNOSTICS]
    assert ints("number_vr", len(DESIGN_NUMBERS), ctypes.c_uint) == [vr[d.name] for d in DESIGN_NUMBERS]
    assert strings("number_names", len(DESIGN_NUMBERS)) == [d.name for d in DESIGN_NUMBERS]
    assert strings("variant_names", len(VARIANTS)) == list(VARIANTS)
    assert ctypes.string_at(ctypes.addressof(ctypes.c_char.in_dll(lib, "variant_list"))).decode() \
        == ", ".join(VARIANTS)
    assert ints("status", len(MPC_STATUS_CODES)) == list(MPC_STATUS_CODES.values())
    assert ints("status_range", 2) == [min(MPC_STATUS_CODES.values()), max(MPC_STATUS_CODES.values())]
    assert ints("modes", 2) == [FEEDBACK, MPC]
    assert ints("kind_index", len(PERTURBATION_KINDS)) == list(range(len(PERTURBATION_KINDS)))
    assert strings("kind_names", len(PERTURBATION_KINDS)) == list(PERTURBATION_KINDS)
    assert strings("reference_kinds", len(REFERENCE_PARAMETERS)) == list(REFERENCE_PARAMETERS)
