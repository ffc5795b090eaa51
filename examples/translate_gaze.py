"""translate-gaze built in Python, as the appendix's rc_translate_gaze builds it in C.

The same task as tasks/translate-gaze.yaml (Table I); tests/test_compiler.py checks that
both compile to the same problem. Run: python examples/translate_gaze.py
"""

import numpy as np

import ccmc

task = ccmc.new_task(command="gaze", name="translate-gaze")
task.add_objective("gaze", weights="HHHLLH", target="command")  # ||W_g (d^g x - d^g x_d)||
task.add_objective("joints", weights="L")  # ||W_j dq||, w_j = [L ... L]
task.add_constraint("joint-limits")  # q_lo - q <= dq <= q_hi - q
task.add_constraint("interval", "gaze", dofs="x y", bound={"relative": 0.001}, when="redundant")
task.add_constraint("interval", "gaze", dofs="rx ry rz", bound=0.001, when="redundant")

if __name__ == "__main__":
    robot = ccmc.load_robot("robots/plrcm.yaml")
    controller = ccmc.Controller(robot, task)
    q = np.zeros(robot.n)
    for _ in range(10):
        result = controller.step(q, [1, 0, 0, 0, 0, 0])  # 1 mm along gaze x
        q = q + result.dq
    print(result.status, np.round(q, 4))
