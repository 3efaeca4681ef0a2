"""Training runs as datasets other tools read: twin.datasets.run_folder reads a run folder (sim or
real) as one record per action; twin.datasets.lerobot writes them in LeRobot's layout (`twin export`)."""
