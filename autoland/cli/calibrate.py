import click


@click.command("calibrate")
def calibrate_command():
    pass
