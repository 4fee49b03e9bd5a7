"""``synergrasp execute PLAN``: reach, preshape, close and lift a grasp plan on the simulated robot."""

from __future__ import annotations

from pathlib import Path

import typer

from synergrasp.cli.app import app
from synergrasp.cli.common import console, emit_json, key_value_table


@app.command("execute")
def execute_command(
    plan_path: Path = typer.Argument(..., metavar="PLAN", help="A grasp plan (synergrasp.plan/1 JSON)."),
    sim: str = typer.Option("mujoco", "--sim", help="mujoco (physics) or kinematic (planned joints only)."),
    report_path: Path | None = typer.Option(None, "--report", help="Write the execution report (JSON) here."),
    mcap_path: Path | None = typer.Option(None, "--mcap", help="Write the motion as ROS 2 MCAP here."),
    csv_path: Path | None = typer.Option(None, "--csv", help="Write the motion as CSV here."),
    rrd_path: Path | None = typer.Option(None, "--rrd", help="Write a rerun recording of the robot's motion."),
    reach_s: float = typer.Option(20.0, "--reach-s", help="Duration of the reach (s)."),
    rate_hz: float = typer.Option(1000.0, "--rate", help="Control rate (Hz)."),
    density: float | None = typer.Option(None, "--density", help="The object's density (kg/m³, > 0) for its simulated "
                                         "mass (default: the plan's density_kg_m3, else 300)."),
    json_out: bool = typer.Option(False, "--json", help="Print the report as one JSON object."),
) -> None:
    """Execute a plan: a minimum-jerk reach by CLIK, the preshape, the closing command, a 10 cm lift.

    The report is written after the motion files (--mcap, --csv, --rrd): it is the unit, and the set
    is complete when it exists."""
    import numpy as np

    from dataclasses import replace

    from synergrasp.atomic import write_json
    from synergrasp.errors import RobotError
    from synergrasp.robot.execute import ExecuteSettings, execute
    from synergrasp.synthesis.plan import check_density, load_plan

    if not (reach_s > 0 and rate_hz > 0):
        raise RobotError("--reach-s and --rate must be positive")
    if density is not None:
        density = check_density(density, "--density")
    plan = load_plan(plan_path)
    if density is not None:
        plan = replace(plan, density_kg_m3=density)
    result = execute(plan, ExecuteSettings(reach_duration_s=reach_s, rate_hz=rate_hz), sim=sim)
    report = result
    if mcap_path or csv_path:
        from synergrasp.robot.export import write_csv, write_mcap

        if mcap_path:
            write_mcap(mcap_path, result)
        if csv_path:
            write_csv(csv_path, result)
    if rrd_path:
        from synergrasp.viz.execution import record_execution

        record_execution(rrd_path, result, plan)
    if report_path:  # last: a report on disk means its motion files are complete (the report is the unit)
        write_json(report_path, report.to_dict())
    if json_out:
        emit_json(report.to_dict())
        return
    t = report.timings
    pre = np.array([v["mean"] for v in report.preshape_joint_error_rad.values()])
    rows = {
        "simulation": report.sim,
        "wrist error": f"{report.wrist_position_error_m * 1e3:.3f} mm, "
                       f"{np.degrees(report.wrist_orientation_error_rad):.3f}°",
        "preshape error (mean |·|)": f"{np.degrees(np.abs(pre).mean()):.2f}°",
        "lifted": report.lifted,
        "held (disturbance test)": report.held,
        "CLIK planning": f"{t['clik_s']:.2f} s",
    }
    if report.physics:
        rows["contacts after closing"] = ", ".join(report.closed_links) or "none"
        rows["object rise"] = f"{report.object_rise_m * 1e3:.1f} mm"
        rows["real-time factor"] = f"{t['realtime_factor']:.1f}×"
        dist = report.disturbance
        rows["closed grasp"] = f"{dist['contacts']} contacts, deepest {dist['max_penetration_mm']:.2f} mm"
        if not report.sim_ok:
            rows["unphysical run"] = report.sim_problem
    console.print(key_value_table(f"execute {plan_path.name}", rows))
