"""The test kit: what several test files share (imported as ``kit.<module>``; test/ is on
sys.path through its conftest)."""
