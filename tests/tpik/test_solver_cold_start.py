"""The solver's kernels are compiled by ``warm_up``. (From a cold start: a fresh process with an
empty numba cache compiles them, and a second one loads them from that cache and solves exactly:
tests/companion/test_ik_warm_up.py, which pays the one cold compile of the suite.)"""

from __future__ import annotations


def test_warm_up_in_process():
    from companion.tpik import _kernels, warm_up

    assert warm_up() >= 0.0
    # every kernel the solver dispatches to from Python has a compiled signature
    for kernel in (_kernels.step_fused, _kernels.prepare_fused, _kernels.select_fused,
                   _kernels.select_mode_kernel, _kernels.solve_mode_kernel):
        assert kernel.signatures, kernel
