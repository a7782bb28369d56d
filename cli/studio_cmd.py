"""reach studio: label and review takes in a browser."""

from __future__ import annotations

import json
import webbrowser

import click

from reach.label.store import labeller_name
from reach.studio.server import open_studio


@click.command()
@click.argument("sessions", metavar="SESSION...", nargs=-1, required=True,
                type=click.Path(exists=True, file_okay=False))
@click.option("--model", "model_path", type=click.Path(exists=True),
              help="A run folder or model.pt: generate motions for goals typed in the page.")
@click.option("--dataset", "dataset_path", type=click.Path(exists=True, file_okay=False),
              help="A built dataset to browse by split (also the nearest real takes for --model).")
@click.option("--host", default="127.0.0.1", show_default=True,
              help="Address to listen on; anything but loopback is reachable from other machines.")
@click.option("--port", default=0, show_default=True, type=click.IntRange(0, 65535),
              help="Port (0: any free port).")
@click.option("--by", "by", help="Who is labelling (a pseudonym; default $REACH_LABELLER or the login name).")
@click.option("--no-browser", is_flag=True, help="Do not open a browser; just print the address.")
@click.option("--json", "as_json", is_flag=True,
              help='Print one JSON line {"url", "token", "port"} on stdout once listening.')
def studio(sessions, model_path, dataset_path, host, port, by, no_browser, as_json):
    """Open the labelling studio for SESSION... in a browser.

    Prints the page's address (with a random token every request needs) on stderr. Keys in
    the page: space play/pause, left/right a frame, j/k next/previous take, 1 and 2 set the
    pick and place frame to the current frame, c confirm, r reject (with a reason), n note,
    u undo, f/s/t front/side/top view. Ctrl-C stops the server.
    """

    studio = open_studio(sessions, model_path=model_path, dataset_path=dataset_path, host=host, port=port,
                         by=labeller_name(by))
    if as_json:
        click.echo(json.dumps({"url": studio.url, "token": studio.token, "port": studio.port}))
    if not no_browser:
        webbrowser.open(studio.url)
    studio.serve()
