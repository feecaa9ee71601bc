"""The test protocol and the test-time experiments: any system's run directory in, tidy test tables out
(``evaluate``), a user's own policy scored the same way (``byo``), and the experiments beyond the paper (``beyond``:
CSI error, phase resolution, jammer motion, RIS size)."""
