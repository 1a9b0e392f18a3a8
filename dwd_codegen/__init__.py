"""dwd_codegen: module descriptions (YAML) -> CasADi wire model -> generated C -> libraries.

Runs on the build machine only; the robot's runtime loads what it writes.
"""
