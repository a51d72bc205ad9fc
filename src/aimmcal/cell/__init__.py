"""The cell over OPC UA: the devices of a workshop behind a server, the procedure as its client.

:mod:`~aimmcal.cell.codec` (the wire format of replies), :mod:`~aimmcal.cell.address_space`
(objects, methods, status codes), :mod:`~aimmcal.cell.server`, :mod:`~aimmcal.cell.client`,
:mod:`~aimmcal.cell.simulated` (the digital twin as a cell) and :mod:`~aimmcal.cell.scoring`
(what ``Simulation.Score`` needs). docs/cell.md documents the address space.
"""

from aimmcal._face import lazy_face

__all__, __getattr__, __dir__ = lazy_face(
    __name__,
    {
        "CellServer": "server",
        "ServerSecurity": "server",
        "serve_forever": "server",
        "CellConnection": "client",
        "ClientSecurity": "client",
        "CellError": "client",
        "connect": "client",
        "simulated_cell": "simulated",
        "encode": "codec",
        "decode": "codec",
        "CodecError": "codec",
        "CallSpec": "address_space",
        "CellScores": "scoring",
    },
)
