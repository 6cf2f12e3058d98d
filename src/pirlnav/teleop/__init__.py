"""Human demonstrations (HD): a browser page and JSON API to drive the agent by keyboard.

`server.py` (Starlette app, uvicorn), `sessions.py` (episode assignment, sessions),
`episode.py` (one episode in the simulator), `journal.py` (every step on disk),
`record.py` (the HD demo dataset, with the SP / FE writers), `static/` (the page),
`driver.py` (the page in headless Chromium, for tests and the latency benchmark).
"""
