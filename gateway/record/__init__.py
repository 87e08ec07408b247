"""The run folder's records: CAN log (candump), run record (ROS 2 MCAP), and MCAP repair.

    from gateway.record import RunRecorder, CycleSample, SeamSample, repair
    rec = RunRecorder(out_dir, robot=robot, nodes=range(1, 7), channel="can0", bitrate=1_000_000)
    rec.can_frame(msg, rx); rec.boot_done(); rec.cycle(CycleSample(...)); rec.seam_frame(t, SeamSample(...))
    rec.move(move_record); rec.event(t, "EMCY 0x8611 node 3", "error")
    folder = rec.close(summary)            # can.log, run.mcap, metadata.yaml, report.json/.md/.html, plots/
    repair(Path("run.mcap"))               # an MCAP cut by a crash → a complete file (the cut one kept as .damaged)

Errors are RecordError (RepairError for repair), one line naming what is wrong and where.
RUN_FOLDER.md describes the files, topics and the crash/repair procedure; ``python -m gateway.record.bench``
measures the recorder's per-cycle cost.
"""
from .errors import RecordError, RepairError
from .messages import CYCLE_TOPICS, TOPICS
from .recorder import RunRecorder
from .repair import RepairResult, repair, repair_mcap
from .rundata import RunData, load_run
from .sample import CycleSample, SeamSample

__all__ = [
    "CYCLE_TOPICS", "CycleSample", "RecordError", "RepairError", "RepairResult", "RunData", "RunRecorder",
    "SeamSample", "TOPICS", "load_run", "repair", "repair_mcap",
]
