"""MCAP recording and offline reading of the project's bags (rosbags / mcap)."""
