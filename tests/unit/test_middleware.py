"""The graph's Fast DDS profile: valid XML, loaded by every process the graph starts."""
import xml.etree.ElementTree as ET

from wpmec_msgs_py.middleware import FASTDDS_PROFILE, PROFILE_VARIABLES, middleware_environment
from wpmec_bringup.graph import graph_environment

NS = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def seconds(el):
    return int(el.find("f:sec", NS).text) + int(el.find("f:nanosec", NS).text) / 1e9


def test_profile_announces_fast_and_forgets_the_dead():
    root = ET.parse(FASTDDS_PROFILE).getroot()
    participant = root.find("f:profiles/f:participant", NS)
    assert participant.get("is_default_profile") == "true"
    disc = participant.find("f:rtps/f:builtin/f:discovery_config", NS)
    announce, lease = seconds(disc.find("f:leaseAnnouncement", NS)), \
        seconds(disc.find("f:leaseDuration", NS))
    assert announce <= 0.5 and lease >= 10 * announce   # many announcements per lease


def test_every_graph_process_gets_the_profile_unless_the_user_chose_one(monkeypatch):
    for v in PROFILE_VARIABLES:
        monkeypatch.delenv(v, raising=False)
    env = graph_environment(42)
    assert all(env[v] == str(FASTDDS_PROFILE) for v in PROFILE_VARIABLES)
    mine = middleware_environment({"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/my.xml"})
    assert mine["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/etc/my.xml"
    assert "FASTDDS_DEFAULT_PROFILES_FILE" not in mine


def test_profile_is_package_data():
    setup = (FASTDDS_PROFILE.parents[1] / "setup.py").read_text()
    assert "package_data={package_name: ['fastdds.xml']}" in setup
