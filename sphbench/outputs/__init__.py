"""What a person or a script reads of an analysis: its JSON (``results``), the text summary
(``summary``), the plots, the HTML report, and the exports for other tools."""
