"""`opto analyze`: the paper's Results section computed from a folder of sessions.

`load` finds and checks sessions, `descriptive` and `inferential` compute the figures,
`questionnaires` scores the instruments, `figures` draws them and `report` writes them out.
"""
