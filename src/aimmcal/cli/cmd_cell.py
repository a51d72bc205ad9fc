"""``aimmcal cell serve``: the simulated workshop's devices as an OPC UA server (docs/cell.md)."""

from __future__ import annotations

import click

from aimmcal.cli._app import cli
from aimmcal.cli._bounds import bounded
from aimmcal.errors import AimmcalError


@cli.group()
def cell() -> None:
    """The devices of a workshop over OPC UA (docs/cell.md); aimmcal run --cell URL is the client."""


@cell.command("serve")
@click.argument("workshop", required=False, type=click.Path(dir_okay=False))
@click.option(
    "--seed", default=0, show_default=True, type=bounded("--seed"), help="Seed of the simulated workshop (as aimmcal run --seed)."
)
@click.option(
    "--errors",
    "errors",
    default=None,
    metavar="ideal|paper-spec|paper-max|FILE",
    help="Error budget of the simulated workshop (default: the workshop file's errors: section, else paper-spec).",
)
@click.option(
    "--endpoint",
    default="opc.tcp://127.0.0.1:4840",
    show_default=True,
    help="opc.tcp://HOST:PORT to listen on; an address other than the loopback needs --certificate.",
)
@click.option(
    "--latency-ms",
    type=click.FloatRange(min=0.0, max=60_000.0),
    default=0.0,
    show_default=True,
    help="Delay every device call by this much (testing a client).",
)
@click.option(
    "--fault",
    "faults",
    multiple=True,
    metavar="CALL:N:TIMES",
    help="The N-th execution of a device call answers BadDeviceFailure TIMES times (e.g. tracker_distances:1:2).",
)
@click.option("--certificate", type=click.Path(dir_okay=False, exists=True), help="Server certificate (PEM or DER).")
@click.option("--private-key", type=click.Path(dir_okay=False, exists=True), help="Server private key (PEM or DER).")
@click.option(
    "--trust",
    "trusted",
    multiple=True,
    type=click.Path(dir_okay=False, exists=True),
    help="A client certificate allowed to open a session (repeatable; needed with --certificate).",
)
@click.option("--secure", is_flag=True, help="Basic256Sha256 SignAndEncrypt even on the loopback.")
@click.option(
    "--no-simulation", is_flag=True, help="Serve the devices as a real cell would: no Simulation object (no Score, no Seed)."
)
def serve_command(
    workshop, seed, errors, endpoint, latency_ms, faults, certificate, private_key, trusted, secure, no_simulation
) -> None:
    """Serve the simulated workshop's devices (and Simulation.Score) until interrupted."""
    from aimmcal.cell.server import Fault, ServerSecurity, check_endpoint, is_loopback, serve_forever
    from aimmcal.cell.simulated import simulated_cell
    from aimmcal.io.paths import check_paths
    from aimmcal.session.simulated import errors_argument
    from aimmcal.simulation.workshop import load_workshop_and_simulation

    errors_file = errors if errors not in (None, "ideal", "paper-spec", "paper-max") else None
    check_paths(inputs=[workshop, errors_file, certificate, private_key, *trusted])  # the server writes no file
    check_endpoint(endpoint)
    parsed = [Fault.parse(f) for f in faults]
    security = None
    if certificate or private_key or trusted or secure or not is_loopback(endpoint):
        if not (certificate and private_key and trusted):
            why = "an endpoint off the loopback" if not is_loopback(endpoint) else "a secure endpoint"
            raise AimmcalError(
                f"{endpoint}: {why} needs --certificate, --private-key and at least one --trust "
                "(Basic256Sha256 SignAndEncrypt, trusted client certificates only)"
            )
        from pathlib import Path

        security = ServerSecurity(Path(certificate), Path(private_key), tuple(Path(t) for t in trusted))
    ws, sim = load_workshop_and_simulation(workshop, errors=errors_argument(errors))
    if sim is None:
        raise AimmcalError(f"{ws.source}: no 'simulation.truth': a simulated cell needs a truth")
    server = simulated_cell(
        ws,
        sim,
        seed,
        endpoint=endpoint,
        latency_s=latency_ms / 1000.0,
        faults=parsed,
        security=security,
        simulation=not no_simulation,
    )

    def ready(url: str) -> None:
        mode = "Basic256Sha256 SignAndEncrypt" if security else "no security (loopback)"
        click.echo(f"cell: serving {url} (workshop {ws.name}, seed {seed}, {mode}); Ctrl-C stops", err=True)

    serve_forever(server, ready=ready)
