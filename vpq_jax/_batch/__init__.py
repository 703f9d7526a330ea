"""Best views for collections of meshes: inputs, jobs, pools, the results store."""
