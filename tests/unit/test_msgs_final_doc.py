"""The `final` flag of /wpmec/decision/devices is documented as the device scheduler sets it
(device_scheduler_node: final = round >= max_rounds): only at round I_max, since the device side
cannot know that the policy will find a round converged; the applied device decision of a slot
that ends sooner has final = 0 (187 of 200 slots in the run of issue 15)."""
from pathlib import Path

import wpmec_msgs_py
from wpmec_msgs_py.schema import DEVICE_DECISION_FIELDS, UAV_DECISION_FIELDS


def _doc(fields, name):
    return next(f.doc for f in fields if f.name == name)


def test_device_final_documented_as_set():
    doc = _doc(DEVICE_DECISION_FIELDS, 'final')
    assert 'I_max' in doc and 'max_rounds' in doc
    assert 'the one applied' not in doc
    assert 'UAV decision has final = 1' in doc
    assert 'applies' in _doc(UAV_DECISION_FIELDS, 'final')
    readme = (Path(wpmec_msgs_py.__file__).resolve().parents[1] / 'README_TOPICS.md').read_text()
    assert doc in readme
