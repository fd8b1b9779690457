"""`opto analyze`: the paper's Results section computed from a folder of sessions.

`load.load_study` puts a study together: `select` finds the sessions, picks those that count
and gives their protocol, `tables` reads the CSV files typed, `rules` checks what types cannot.
`descriptive`, `inferential` and `questionnaires` compute the figures (DataFrames in,
DataFrames or small frozen records out), `results` assembles them into the typed `Stats`,
`report` writes them out and `figures` draws them (matplotlib loads only there). Synthetic
sessions to run it on are test support: `opto_cli.testing.synthetic`.
"""
