"""The report: the thesis's figures (figures, ``hexpipe figures``) and the HTML page (page,
``hexpipe report``)."""
