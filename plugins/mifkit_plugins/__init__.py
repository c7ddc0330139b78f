"""Built-in mifkit stages, registered through the `mifkit` entry-point group like any third-party plugin."""
