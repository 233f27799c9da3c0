"""The "Central pattern generator and environment" section: the thesis's Chapter-3 figures in its order."""

from __future__ import annotations

from markupsafe import Markup

from hexpipe.report.document import Report

#: Chapter-3 figures of the "cpg" section in the thesis's order (those not drawn are skipped; the rest follow).
CPG_ORDER = (
    "fig02_control_loop",
    "fig03_pipeline",
    "fig04_robot",
    "table_robot_parameters",
    "fig05_hip_range",
    "fig06_leg_range",
    "fig07_joint_filter",
    "fig08_09_hopf_omega",
    "fig10_11_hopf_mu",
    "fig12_14_hopf_beta",
    "fig15_gait_transition",
    "fig16_transition_delta10",
    "fig17_transition_delta2",
    "table04_mapping_ranges",
    "table07_reward_factors",
    "fig18_offset_normalisation",
    "fig19_torque_normalisation",
    "fig20_height_normalisation",
    "fig21_vertical_motion",
    "fig22_actor_network",
    "fig23_critic_network",
    "fig24_start_offsets",
)


def build(rep: Report) -> None:
    if not any(m["section"] == "cpg" for m in rep.manifest):
        return
    # thesis order: control loop and pipeline, the robot, filtering, CPG, mapping, reward, normalisations,
    # networks, start offsets
    figures = "\n".join([rep.figures(CPG_ORDER), rep.rest_of("cpg")])
    rep.section("cpg", "Central pattern generator and environment", figures=Markup(figures))
