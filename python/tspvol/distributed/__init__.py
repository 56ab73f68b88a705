"""tspvol on a Dask cluster (dask.distributed): building a store with the workers, sort-last
rendering with subtrees of the octree owned by workers, animations split into step ranges, and
stores every worker reaches (a shared file system, or an object store such as S3).

One machine without a cluster stays the default: nothing here is imported unless a ``client=``
(or ``--scheduler``) or a URL store is asked for. See the README's "Clusters" section.
"""
