"""Edge modules handing c3dlazy data to other libraries (optional extras).

``pandas`` (:func:`c3dlazy.integrations.pandas.to_dataframe`), ``xarray_backend``
(``xr.open_dataset(path, engine="c3dlazy")``) and ``dask`` (also importable as
``c3dlazy.dask``). Each imports its optional package itself; importing this
package imports none of them, and nothing in the core imports this package.
"""
